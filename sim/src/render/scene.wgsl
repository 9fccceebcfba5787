// aviary's one render pass: RGB, instance id and planar depth (metres) for each view.

struct View {
    view_proj: mat4x4<f32>,
    inv_view_proj: mat4x4<f32>,
    cam_pos: vec4<f32>,
    cam_fwd: vec4<f32>,
    sun: vec4<f32>,        // xyz towards the sun, w intensity
    params: vec4<f32>,     // x ambient, y noise amplitude
    noise_offset: vec4<f32>,
    sky_zenith: vec4<f32>,
    sky_horizon: vec4<f32>,
};

@group(0) @binding(0) var<uniform> view: View;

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

fn hash3(p: vec3<f32>) -> f32 {
    var q = fract(p * 0.1031);
    q = q + dot(q, q.yzx + 33.33);
    return fract((q.x + q.y) * q.z);
}

fn value_noise(p: vec3<f32>) -> f32 {
    let i = floor(p);
    let f = fract(p);
    let u = f * f * (3.0 - 2.0 * f);
    let a = mix(hash3(i), hash3(i + vec3<f32>(1.0, 0.0, 0.0)), u.x);
    let b = mix(hash3(i + vec3<f32>(0.0, 1.0, 0.0)), hash3(i + vec3<f32>(1.0, 1.0, 0.0)), u.x);
    let c = mix(hash3(i + vec3<f32>(0.0, 0.0, 1.0)), hash3(i + vec3<f32>(1.0, 0.0, 1.0)), u.x);
    let d = mix(hash3(i + vec3<f32>(0.0, 1.0, 1.0)), hash3(i + vec3<f32>(1.0, 1.0, 1.0)), u.x);
    return mix(mix(a, b, u.y), mix(c, d, u.y), u.z);
}

// Texture noise in [-1, 1] for a material at a world position.
fn texture(material: u32, p: vec3<f32>) -> f32 {
    let q = p + view.noise_offset.xyz;
    switch material {
        case 1u: { return (0.6 * value_noise(q * 3.0) + 0.4 * value_noise(q * 11.0)) * 2.0 - 1.0; }
        case 2u: { return (0.5 * value_noise(q * 9.0) + 0.5 * value_noise(q * 23.0)) * 2.0 - 1.0; }
        case 3u: { return value_noise(q * vec3<f32>(40.0, 40.0, 3.0)) * 2.0 - 1.0; }
        case 4u: { return (value_noise(q * 60.0) * 2.0 - 1.0) * 0.3; }
        default: { return 0.0; }
    }
}

// Id and depth share one two-channel integer target (the depth as raw f32 bits): integer
// targets are renderable on every backend, R32Float is not on GL.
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

// The sky: a full-view triangle at the far plane, drawn last with a less-equal depth test so
// it only fills pixels nothing else covered. Id 0, depth 0 (no surface).

struct SkyOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) ndc: vec2<f32>,
};

@vertex
fn vs_sky(@builtin(vertex_index) i: u32) -> SkyOut {
    let xy = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u)) * 2.0 - 1.0;
    var out: SkyOut;
    out.clip = vec4<f32>(xy, 1.0, 1.0);
    out.ndc = xy;
    return out;
}

@fragment
fn fs_sky(in: SkyOut) -> FsOut {
    let near = view.inv_view_proj * vec4<f32>(in.ndc, 0.0, 1.0);
    let far = view.inv_view_proj * vec4<f32>(in.ndc, 1.0, 1.0);
    let dir = normalize(far.xyz / far.w - near.xyz / near.w);
    let t = clamp(dir.z, 0.0, 1.0);
    var out: FsOut;
    out.colour = vec4<f32>(mix(view.sky_horizon.xyz, view.sky_zenith.xyz, sqrt(t)), 1.0);
    out.id_depth = vec2<u32>(0u, 0u);
    return out;
}
