// aviary's one render pass per view: RGB, instance id and planar depth (metres). Pixels no
// surface covers keep the pass's clear values: the sky colour, id 0, depth 0.

struct View {
    view_proj: mat4x4<f32>,
    cam_pos: vec4<f32>,
    cam_fwd: vec4<f32>,
    sun: vec4<f32>,        // xyz towards the sun, w intensity
    params: vec4<f32>,     // x ambient, y noise amplitude, z near plane
    noise_offset: vec4<f32>,
};

@group(0) @binding(0) var<uniform> view: View;

// Set per pipeline: an orthographic camera (top-down maps) or a pinhole. A pipeline constant
// rather than a uniform: software rasterisers run both sides of a uniform branch.
override ORTHOGRAPHIC: bool = false;

struct VsIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) translation_yaw: vec4<f32>,
    @location(3) scale: vec3<f32>,
    @location(4) material: u32,
    @location(5) colour: vec3<f32>,
    @location(6) object_id: u32,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec3<f32>,
    @location(3) @interpolate(flat) material: u32,
    @location(4) @interpolate(flat) object_id: u32,
};

fn rotate_z(v: vec3<f32>, c: f32, s: f32) -> vec3<f32> {
    return vec3<f32>(c * v.x - s * v.y, s * v.x + c * v.y, v.z);
}

@vertex
fn vs_main(in: VsIn) -> VsOut {
    let c = cos(in.translation_yaw.w);
    let s = sin(in.translation_yaw.w);
    let world = rotate_z(in.position * in.scale, c, s) + in.translation_yaw.xyz;
    var out: VsOut;
    out.clip = view.view_proj * vec4<f32>(world, 1.0);
    out.world = world;
    out.normal = rotate_z(in.normal / in.scale, c, s);
    out.colour = in.colour;
    out.material = in.material;
    out.object_id = in.object_id;
    return out;
}

fn hash2(p: vec2<f32>) -> f32 {
    var q = fract(p * vec2<f32>(0.1031, 0.1030));
    q = q + dot(q, q.yx + 33.33);
    return fract((q.x + q.y) * q.x);
}

// 2-D value noise in [0, 1]: four hashes per octave (3-D noise costs eight, and on a software
// rasteriser the texture noise is a third of the frame time).
fn value_noise(p: vec2<f32>) -> f32 {
    let i = floor(p);
    let f = fract(p);
    let u = f * f * (3.0 - 2.0 * f);
    let a = mix(hash2(i), hash2(i + vec2<f32>(1.0, 0.0)), u.x);
    let b = mix(hash2(i + vec2<f32>(0.0, 1.0)), hash2(i + vec2<f32>(1.0, 1.0)), u.x);
    return mix(a, b, u.y);
}

// Texture noise in [-1, 1] for a material at a world position. Surfaces that are not
// horizontal get a skewed projection so the pattern does not smear along z.
fn texture(material: u32, p: vec3<f32>) -> f32 {
    let q = p + view.noise_offset.xyz;
    switch material {
        case 1u: { return (0.6 * value_noise(q.xy * 3.0) + 0.4 * value_noise(q.xy * 11.0)) * 2.0 - 1.0; }
        case 2u: {
            let s = vec2<f32>(q.x + 0.7 * q.z, q.y - 0.6 * q.z);
            return (0.5 * value_noise(s * 9.0) + 0.5 * value_noise(s * 23.0)) * 2.0 - 1.0;
        }
        case 3u: { return value_noise(vec2<f32>((q.x - q.y) * 40.0, q.z * 3.0)) * 2.0 - 1.0; }
        case 4u: { return (value_noise(vec2<f32>(q.x + q.z, q.y - q.z) * 60.0) * 2.0 - 1.0) * 0.3; }
        default: { return 0.0; }
    }
}

struct FsOut {
    @location(0) colour: vec4<f32>,
    @location(1) id_depth: vec2<u32>,
};

@fragment
fn fs_main(in: VsOut) -> FsOut {
    let albedo = in.colour * (1.0 + view.params.y * texture(in.material, in.world));
    let lambert = max(dot(normalize(in.normal), view.sun.xyz), 0.0);
    let rgb = albedo * (view.params.x + view.sun.w * lambert);
    var out: FsOut;
    out.colour = vec4<f32>(clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
    out.id_depth = vec2<u32>(in.object_id, bitcast<u32>(dot(in.world - view.cam_pos.xyz, view.cam_fwd.xyz)));
    return out;
}

// Spheres are drawn as camera-facing quads and ray-traced per fragment: exact silhouettes and
// depths (the same sphere the collider is) for two triangles instead of hundreds.

struct InstIn {
    @location(2) translation_yaw: vec4<f32>,
    @location(3) scale: vec3<f32>,
    @location(4) material: u32,
    @location(5) colour: vec3<f32>,
    @location(6) object_id: u32,
};

struct SphereOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) @interpolate(flat) centre_radius: vec4<f32>,
    @location(2) @interpolate(flat) colour: vec3<f32>,
    @location(3) @interpolate(flat) material: u32,
    @location(4) @interpolate(flat) object_id: u32,
};

@vertex
fn vs_sphere(@builtin(vertex_index) index: u32, inst: InstIn) -> SphereOut {
    let vi = index % 6u;
    // Two triangles: (-1,-1) (1,-1) (1,1) and (-1,-1) (1,1) (-1,1).
    let corner = vec2<f32>(
        select(-1.0, 1.0, vi == 1u || vi == 2u || vi == 4u),
        select(-1.0, 1.0, vi == 2u || vi == 4u || vi == 5u),
    );
    let c = inst.translation_yaw.xyz;
    let r = inst.scale.x;
    var fwd: vec3<f32>;
    var plane_centre: vec3<f32>;
    var half: f32;
    if (ORTHOGRAPHIC) {
        // Orthographic: every ray is parallel to the optical axis.
        fwd = view.cam_fwd.xyz;
        plane_centre = c - fwd * r;
        half = r;
    } else {
        // The quad lies in the plane through the sphere's nearest point, sized to the cone of
        // rays that can touch the sphere.
        let to_c = c - view.cam_pos.xyz;
        let d = length(to_c);
        fwd = to_c / d;
        let p = max(d - r, view.params.z * 2.0);
        half = 1.01 * p * r * inverseSqrt(max(d * d - r * r, 1e-12));
        plane_centre = view.cam_pos.xyz + fwd * p;
    }
    let up_hint = select(vec3<f32>(0.0, 0.0, 1.0), vec3<f32>(1.0, 0.0, 0.0), abs(fwd.z) > 0.99);
    let right = normalize(cross(fwd, up_hint));
    let up = cross(right, fwd);
    let world = plane_centre + (right * corner.x + up * corner.y) * half;
    var out: SphereOut;
    out.clip = view.view_proj * vec4<f32>(world, 1.0);
    out.world = world;
    out.centre_radius = vec4<f32>(c, r);
    out.colour = inst.colour;
    out.material = inst.material;
    out.object_id = inst.object_id;
    return out;
}

struct SphereFsOut {
    @location(0) colour: vec4<f32>,
    @location(1) id_depth: vec2<u32>,
    @builtin(frag_depth) depth: f32,
};

@fragment
fn fs_sphere(in: SphereOut) -> SphereFsOut {
    let c = in.centre_radius.xyz;
    let r = in.centre_radius.w;
    var origin: vec3<f32>;
    var dir: vec3<f32>;
    if (ORTHOGRAPHIC) {
        dir = view.cam_fwd.xyz;
        origin = in.world - dir * (2.0 * r);
    } else {
        origin = view.cam_pos.xyz;
        dir = normalize(in.world - origin);
    }
    let oc = origin - c;
    let b = dot(dir, oc);
    let disc = b * b - (dot(oc, oc) - r * r);
    if (disc < 0.0) {
        discard;
    }
    let p = origin + dir * (-b - sqrt(disc));
    let n = (p - c) / r;
    let albedo = in.colour * (1.0 + view.params.y * texture(in.material, p));
    let lambert = max(dot(n, view.sun.xyz), 0.0);
    let rgb = albedo * (view.params.x + view.sun.w * lambert);
    let clip = view.view_proj * vec4<f32>(p, 1.0);
    var out: SphereFsOut;
    out.colour = vec4<f32>(clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
    out.id_depth = vec2<u32>(in.object_id, bitcast<u32>(dot(p - view.cam_pos.xyz, view.cam_fwd.xyz)));
    out.depth = clip.z / clip.w;
    return out;
}
