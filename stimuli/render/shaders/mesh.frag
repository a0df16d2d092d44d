#version 330 core
// Matte (Lambert) shading for morphlab's scene (render/renderer.py): a sky/ground ambient term and one
// directional light with a shadow map, read with one filtered depth comparison (four texels; pyrender's own
// shader takes 36 per pixel, the main cost on a software renderer). The figure is coloured per vertex, the
// floor's checker or grid is computed here and box-filtered analytically (a mipmapped texture costs a software
// renderer more than the rest of the shading), point-light dots glow (emissive). Colours are linear with
// gamma 2 (square in, square root out): pow() is costly on a software renderer.
struct DirectionalLight {
    vec3 direction;
    vec3 color;
    float intensity;
#ifdef DIRECTIONAL_LIGHT_SHADOWS
    sampler2DShadow shadow_map;  // compares and filters (GL_TEXTURE_COMPARE_MODE); outside it: lit (border 1)
    mat4 light_matrix;
#endif
};

struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
};

uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform vec3 ambient_light;
uniform Material material;

in vec3 frag_normal;
#ifdef TEXCOORD_0_LOC
in vec2 uv_0;  // the floor, in tiles
#endif
#ifdef COLOR_0_LOC
in vec4 vertex_color;
#endif
#ifdef DIRECTIONAL_LIGHT_SHADOWS
in vec3 light_position;
#endif

out vec4 frag_color;

#ifdef TEXCOORD_0_LOC
// 0 on light, 1 on dark floor, averaged over the pixel's footprint (a box filter: no shimmer in the distance)
float floor_dark(vec2 p)
{
    vec2 w = fwidth(p) + 1e-3;
#if FLOOR_CHECKER
    // checker: tiles with floor(x) + floor(z) odd are dark; the integral of the square wave is a triangle wave
    vec2 i = 2.0 * (abs(fract((p - 0.5 * w) * 0.5) - 0.5) - abs(fract((p + 0.5 * w) * 0.5) - 0.5)) / w;
    return 0.5 - 0.5 * i.x * i.y;
#else
    // grid: dark lines FLOOR_LINE tiles wide, centred on the tile borders
    vec2 a = p + 0.5 * FLOOR_LINE + 0.5 * w;
    vec2 b = a - w;
    vec2 line = (floor(a) + min(fract(a) / FLOOR_LINE, 1.0) - floor(b) - min(fract(b) / FLOOR_LINE, 1.0)) * FLOOR_LINE / w;
    return 1.0 - (1.0 - line.x) * (1.0 - line.y);
#endif
}
#endif

void main()
{
    vec4 base = material.base_color_factor;
#ifdef TEXCOORD_0_LOC
    base.rgb = mix(FLOOR_LIGHT, FLOOR_DARK, floor_dark(uv_0));
#endif
#ifdef COLOR_0_LOC
    base *= vertex_color;
#endif
    vec3 n = normalize(frag_normal);
    vec3 l = -normalize(directional_lights[0].direction);
    float lit = max(dot(n, l), 0.0);
#ifdef DIRECTIONAL_LIGHT_SHADOWS
    vec3 c = light_position;
    lit *= texture(directional_lights[0].shadow_map, vec3(c.xy, min(c.z, 1.0) - max(0.002 * (1.0 - lit), 0.0005)));
#endif
    vec3 light = ambient_light * (0.8 + 0.2 * n.y) + directional_lights[0].color * directional_lights[0].intensity * lit;
    vec3 color = base.rgb * light + material.emissive_factor;
    frag_color = vec4(sqrt(clamp(color, 0.0, 1.0)), 1.0);
}
