#version 330 core
// Matte (Lambert) shading: a sky/ground ambient term, directional lights, a bilinear-filtered shadow-map
// comparison (four texels: pyrender's own shader takes 36 per pixel, the main cost on a software renderer),
// an optional base-colour texture (the floor, stored linear) and an emissive term (point-light dots). Colours
// are linear with gamma 2 (square in, square root out): pow() is costly on a software renderer.
struct DirectionalLight {
    vec3 direction;
    vec3 color;
    float intensity;
#ifdef DIRECTIONAL_LIGHT_SHADOWS
    sampler2D shadow_map;
    mat4 light_matrix;
#endif
};

struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
#ifdef HAS_BASE_COLOR_TEX
    sampler2D base_color_texture;
#endif
};

uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform int n_directional_lights;
uniform vec3 ambient_light;
uniform Material material;

in vec3 frag_position;
in vec3 frag_normal;
#ifdef TEXCOORD_0_LOC
in vec2 uv_0;
#endif
#ifdef DIRECTIONAL_LIGHT_SHADOWS
in vec3 light_position;
#endif

out vec4 frag_color;

#ifdef DIRECTIONAL_LIGHT_SHADOWS
float lit_fraction(vec3 c, sampler2D shadow_map, float nl)
{
    if (c.z > 1.0 || any(lessThan(c.xy, vec2(0.0))) || any(greaterThan(c.xy, vec2(1.0)))) {
        return 1.0;
    }
    float compare = c.z - max(0.002 * (1.0 - nl), 0.0005);
    ivec2 size = textureSize(shadow_map, 0);
    vec2 t = c.xy * vec2(size) - 0.5;
    vec2 f = fract(t);
    ivec2 i = clamp(ivec2(floor(t)), ivec2(0), size - 2);
    float lb = step(compare, texelFetch(shadow_map, i, 0).r);
    float rb = step(compare, texelFetch(shadow_map, i + ivec2(1, 0), 0).r);
    float lt = step(compare, texelFetch(shadow_map, i + ivec2(0, 1), 0).r);
    float rt = step(compare, texelFetch(shadow_map, i + ivec2(1, 1), 0).r);
    return mix(mix(lb, rb, f.x), mix(lt, rt, f.x), f.y);
}
#endif

void main()
{
    vec4 base = material.base_color_factor;
#ifdef HAS_BASE_COLOR_TEX
    vec4 tex = texture(material.base_color_texture, uv_0);
    base *= tex;
#endif
    vec3 n = normalize(frag_normal);
    vec3 light = ambient_light * (0.8 + 0.2 * n.y);
    for (int i = 0; i < n_directional_lights; i++) {
        vec3 l = -normalize(directional_lights[i].direction);
        float nl = max(dot(n, l), 0.0);
        float lit = nl;
#ifdef DIRECTIONAL_LIGHT_SHADOWS
        if (i == 0 && nl > 0.0) {  // only the first light casts shadows (render/renderer.py)
            lit *= lit_fraction(light_position, directional_lights[i].shadow_map, nl);
        }
#endif
        light += directional_lights[i].color * directional_lights[i].intensity * lit;
    }
    vec3 color = base.rgb * light + material.emissive_factor;
    frag_color = vec4(sqrt(clamp(color, 0.0, 1.0)), 1.0);
}
