#version 330 core
// Lit pass of posenet's renderer: lighting is evaluated per vertex (Gouraud shading) from
// pyrender's light and material uniforms. On Mesa's llvmpipe per-pixel lighting nearly doubles
// the cost of the lit pass, which would cost the generator its throughput target; surfaces that
// must show light fall-off (the table) are tessellated instead. Each interpolated output adds
// to llvmpipe's per-triangle set-up, so untextured surfaces pass one colour and textured ones
// two vec4s. Every posenet mesh carries texture coordinates, so HAS_BASE_COLOR_TEX alone marks
// a textured surface. pyrender assigns the attribute locations through the *_LOC defines; posenet
// uploads position, normal and texcoord_0 only.
struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
};
struct PointLight {
    vec3 color;
    float intensity;
    vec3 position;
};
struct SpotLight {
    vec3 color;
    float intensity;
    vec3 position;
    vec3 direction;
    float light_angle_scale;
    float light_angle_offset;
};
// Declared exactly as in mesh.frag: a uniform shared by both stages must have one type.
struct Material {
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
#ifdef HAS_BASE_COLOR_TEX
    sampler2D base_color_texture;
#endif
};

layout(location = 0) in vec3 position;
#ifdef NORMAL_LOC
layout(location = NORMAL_LOC) in vec3 normal;
#endif
#ifdef TEXCOORD_0_LOC
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;
#endif
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 M;
uniform mat4 V;
uniform mat4 P;
uniform Material material;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform int n_directional_lights;
uniform PointLight point_lights[MAX_POINT_LIGHTS];
uniform int n_point_lights;
uniform SpotLight spot_lights[MAX_SPOT_LIGHTS];
uniform int n_spot_lights;
uniform vec3 cam_pos;
uniform vec3 ambient_light;

#ifdef HAS_BASE_COLOR_TEX
// Light reflected toward the camera, split so that the texture scales the diffuse part:
// colour = texture * diffuse + specular (linear values), with the texture coordinates packed
// into the fourth components.
out vec4 diffuse_u;
out vec4 specular_v;
#else
out vec3 linear_color;
#endif

const float INV_PI = 0.3183098861837907;

float shininess_of(float roughness)
{
    float r2 = roughness * roughness;
    return clamp(2.0 / (r2 * r2) - 2.0, 1.0, 2000.0);
}

// Adds one light's Lambert term (without albedo) and normalised Blinn-Phong lobe.
void accumulate(vec3 n, vec3 v, vec3 l, vec3 radiance, float shininess,
                inout vec3 diffuse, inout vec3 lobe)
{
    float nl = max(dot(n, l), 0.0);
    float nh = max(dot(n, normalize(l + v)), 0.0);
    vec3 incoming = radiance * nl * INV_PI;
    diffuse += incoming;
    lobe += incoming * (shininess + 8.0) * 0.125 * pow(nh, shininess);
}

void main()
{
    mat4 model = M * inst_m;
    vec4 world = model * vec4(position, 1.0);
    gl_Position = P * V * world;
#ifdef NORMAL_LOC
    // Poses are rigid, so the rotation block maps normals; no matrix inverse per vertex.
    vec3 n = normalize(mat3(model) * normal);
#else
    vec3 n = vec3(0.0, 0.0, 1.0);
#endif
    vec3 p = world.xyz;
    vec3 v = normalize(cam_pos - p);
    float metallic = clamp(material.metallic_factor, 0.0, 1.0);
    float shininess = shininess_of(clamp(material.roughness_factor, 0.05, 1.0));

    vec3 diffuse = vec3(0.0);
    vec3 lobe = vec3(0.0);
    for (int i = 0; i < n_directional_lights; i++) {
        accumulate(n, v, -directional_lights[i].direction,
                   directional_lights[i].intensity * directional_lights[i].color,
                   shininess, diffuse, lobe);
    }
    for (int i = 0; i < n_point_lights; i++) {
        vec3 to_light = point_lights[i].position - p;
        float d2 = max(dot(to_light, to_light), 1e-6);
        accumulate(n, v, to_light * inversesqrt(d2),
                   point_lights[i].intensity / d2 * point_lights[i].color,
                   shininess, diffuse, lobe);
    }
    for (int i = 0; i < n_spot_lights; i++) {
        vec3 to_light = spot_lights[i].position - p;
        float d2 = max(dot(to_light, to_light), 1e-6);
        vec3 l = to_light * inversesqrt(d2);
        float cone = clamp(dot(spot_lights[i].direction, -l) * spot_lights[i].light_angle_scale
                           + spot_lights[i].light_angle_offset, 0.0, 1.0);
        accumulate(n, v, l, cone * cone * spot_lights[i].intensity / d2 * spot_lights[i].color,
                   shininess, diffuse, lobe);
    }
    // Colours are display values; squaring approximates the sRGB decoding.
    vec3 base = material.base_color_factor.rgb;
    vec3 albedo = base * base;
    vec3 diffuse_light = (1.0 - metallic) * diffuse + ambient_light;
    vec3 specular_light = mix(vec3(0.04), albedo, metallic) * lobe;
#ifdef HAS_BASE_COLOR_TEX
    // posenet passes the pattern's rotation and frequency as (f cos a, f sin a) in the unused
    // emissive factor; texcoord_0 is the planar projection of the surface's own frame.
    vec2 t = texcoord_0;
    vec3 r = material.emissive_factor;
    diffuse_u = vec4(albedo * diffuse_light, r.x * t.x - r.y * t.y);
    specular_v = vec4(specular_light, r.y * t.x + r.x * t.y);
#else
    linear_color = albedo * diffuse_light + specular_light;
#endif
}
