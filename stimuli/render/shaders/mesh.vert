#version 330 core
// morphlab's matte shading for pyrender (see render/renderer.py): the meshes move rigidly, so the normal
// matrix is the model matrix's rotation.
layout(location = 0) in vec3 position;
#ifdef NORMAL_LOC
layout(location = NORMAL_LOC) in vec3 normal;
#endif
#ifdef TEXCOORD_0_LOC
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;
#endif
#ifdef COLOR_0_LOC
layout(location = COLOR_0_LOC) in vec4 color_0;  // the figure's parts, merged into one mesh (render/skin.py)
out vec4 vertex_color;
#endif
layout(location = INST_M_LOC) in mat4 inst_m;

#ifdef DIRECTIONAL_LIGHT_SHADOWS
// as in mesh.frag: the light-space position is affine in the vertex, so it is interpolated, not computed per pixel
struct DirectionalLight {
    vec3 direction;
    vec3 color;
    float intensity;
    sampler2DShadow shadow_map;
    mat4 light_matrix;
};
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
out vec3 light_position;  // of the first directional light, the one that casts shadows
#endif

uniform mat4 M;
uniform mat4 V;
uniform mat4 P;

out vec3 frag_normal;
#ifdef TEXCOORD_0_LOC
out vec2 uv_0;
#endif

void main()
{
    mat4 model = M * inst_m;
    vec4 world = model * vec4(position, 1.0);
#ifdef NORMAL_LOC
    frag_normal = mat3(model) * normal;
#else
    frag_normal = vec3(0.0, 1.0, 0.0);
#endif
#ifdef TEXCOORD_0_LOC
    uv_0 = texcoord_0;
#endif
#ifdef COLOR_0_LOC
    vertex_color = color_0;
#endif
#ifdef DIRECTIONAL_LIGHT_SHADOWS
    light_position = (directional_lights[0].light_matrix * world).xyz * 0.5 + 0.5;
#endif
    gl_Position = P * V * world;
}
