#version 330 core
// Label pass: a constant colour per node encodes the instance id exactly (no lighting, no
// multisampling, no blending of neighbouring surfaces).
uniform vec3 color;
out vec4 frag_color;

void main()
{
    frag_color = vec4(color, 1.0);
}
