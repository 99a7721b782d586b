// socnav render: one pipeline for scene triangles and people.
// Colour model (same as the ray caster, see prep.rs): srgb(vertex colour × person colour ×
// srgb_decode(nearest texel)); z-depth is interpolated perspective-correctly and written to an
// R32Float target; the mask comes from the instance.

struct Camera {
    view_proj: mat4x4<f32>,
    eye_far: vec4<f32>,   // xyz eye, w far (max depth)
    forward: vec4<f32>,
};

@group(0) @binding(0) var<uniform> cam: Camera;
@group(1) @binding(0) var tex: texture_2d_array<f32>;

struct VsIn {
    @location(0) pos: vec3<f32>,
    @location(1) color: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) layer: i32,
    @location(4) offset: vec4<f32>,    // xyz translation
    @location(5) rot: vec4<f32>,       // cos yaw, sin yaw
    @location(6) tint: vec4<f32>,      // rgb
    @location(7) mask: u32,
};

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) color: vec3<f32>,
    @location(1) uv: vec2<f32>,
    @location(2) @interpolate(flat) layer: i32,
    @location(3) @interpolate(flat) mask: u32,
    @location(4) z: f32,
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    let c = v.rot.x;
    let s = v.rot.y;
    // rotation about +Y by yaw, then translation
    let world = vec3<f32>(c * v.pos.x + s * v.pos.z, v.pos.y, -s * v.pos.x + c * v.pos.z) + v.offset.xyz;
    var o: VsOut;
    o.clip = cam.view_proj * vec4<f32>(world, 1.0);
    o.color = v.color * v.tint.rgb;
    o.uv = v.uv;
    o.layer = v.layer;
    o.mask = v.mask;
    o.z = dot(world - cam.eye_far.xyz, cam.forward.xyz);
    return o;
}

struct FsOut {
    @location(0) rgb: vec4<f32>,
    @location(1) depth: f32,
    @location(2) mask: u32,
};

fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let lo = c / 12.92;
    let hi = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(hi, lo, c <= vec3<f32>(0.04045));
}

fn linear_to_srgb(x: vec3<f32>) -> vec3<f32> {
    let c = clamp(x, vec3<f32>(0.0), vec3<f32>(1.0));
    let lo = c * 12.92;
    let hi = 1.055 * pow(c, vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(hi, lo, c <= vec3<f32>(0.0031308));
}

@fragment
fn fs_main(i: VsOut) -> FsOut {
    var lin = i.color;
    if (i.layer >= 0) {
        let size = i32(textureDimensions(tex).x);
        let f = i.uv - floor(i.uv);
        let texel = min(vec2<i32>(f * f32(size)), vec2<i32>(size - 1));
        let t = textureLoad(tex, texel, i.layer, 0);
        lin = lin * srgb_to_linear(t.rgb);
    }
    var o: FsOut;
    o.rgb = vec4<f32>(linear_to_srgb(lin), 1.0);
    o.depth = min(i.z, cam.eye_far.w);
    o.mask = i.mask;
    return o;
}
