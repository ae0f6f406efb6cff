#version 330 core
// Lit pass of posenet's renderer: applies the optional texture to the per-vertex lighting of
// mesh.vert and encodes the result for display.
struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
#ifdef HAS_BASE_COLOR_TEX
    sampler2D base_color_texture;
#endif
};

uniform Material material;

#ifdef HAS_BASE_COLOR_TEX
in vec4 diffuse_u;
in vec4 specular_v;
#else
in vec3 linear_color;
#endif

out vec4 frag_color;

void main()
{
#ifdef HAS_BASE_COLOR_TEX
    vec3 tex = texture(material.base_color_texture, vec2(diffuse_u.w, specular_v.w)).rgb;
    // Squaring approximates the sRGB decoding, the square root the encoding, at a fraction
    // of the cost of pow.
    vec3 color = tex * tex * diffuse_u.rgb + specular_v.rgb;
#else
    vec3 color = linear_color;
#endif
    frag_color = vec4(sqrt(clamp(color, 0.0, 1.0)), 1.0);
}
