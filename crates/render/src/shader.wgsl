// socnav render: one pipeline for scene triangles and people.
// Colour model (same as the ray caster, see prep.rs): srgb(vertex colour × person colour ×
// srgb_decode(nearest texel)); the texture and the target are sRGB formats, so the decode and the
// encode are the formats' and the shader works in linear light. The mask goes to alpha (k/255 is
// stored exactly as the byte k); z-depth is read back from the depth buffer.

struct Camera {
    view_proj: mat4x4<f32>,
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
    return o;
}

@fragment
fn fs_main(i: VsOut) -> @location(0) vec4<f32> {
    var lin = i.color;
    if (i.layer >= 0) {
        let size = i32(textureDimensions(tex).x);
        let f = i.uv - floor(i.uv);
        let texel = min(vec2<i32>(f * f32(size)), vec2<i32>(size - 1));
        lin = lin * textureLoad(tex, texel, i.layer, 0).rgb;
    }
    return vec4<f32>(clamp(lin, vec3<f32>(0.0), vec3<f32>(1.0)), f32(i.mask) / 255.0);
}
