#version 330 core
// pyrender 0.1.45 mesh_depth shader (MIT licence), unchanged: the shadow-map pass

out vec4 frag_color;

void main()
{
    frag_color = vec4(1.0);
}
