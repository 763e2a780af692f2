// Batched depth rendering of pose hypotheses into the tiles of an atlas.
//
// Each instance is one hypothesis: its rotation rows and translation (camera_from_object),
// its crop intrinsics, and its tile in the atlas. The vertex shader writes clip
// coordinates directly (no division, so vertices behind the camera are clipped, not
// wrapped); the fragment shader drops fragments outside the instance's tile and writes
// the camera-frame depth z in metres.

struct Instance {
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
    intrinsics: vec4<f32>,
    tile: vec4<f32>,
};

struct Globals {
    // atlas width, atlas height, near, far
    atlas: vec4<f32>,
};

@group(0) @binding(0) var<storage, read> instances: array<Instance>;
@group(0) @binding(1) var<uniform> globals: Globals;

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) depth_m: f32,
    @location(1) @interpolate(flat) tile: vec4<f32>,
};

@vertex
fn vs(@location(0) p: vec3<f32>, @builtin(instance_index) i: u32) -> VsOut {
    let inst = instances[i];
    let q = vec3<f32>(
        dot(inst.r0.xyz, p) + inst.r0.w,
        dot(inst.r1.xyz, p) + inst.r1.w,
        dot(inst.r2.xyz, p) + inst.r2.w,
    );
    // Crop pixel u = fx x/z + cx (centres at integers); framebuffer X = u + tile + 0.5.
    let w = globals.atlas.x;
    let h = globals.atlas.y;
    let near = globals.atlas.z;
    let far = globals.atlas.w;
    let x_fb = inst.intrinsics.x * q.x + (inst.intrinsics.z + inst.tile.x + 0.5) * q.z;
    let y_fb = inst.intrinsics.y * q.y + (inst.intrinsics.w + inst.tile.y + 0.5) * q.z;
    var out: VsOut;
    out.clip = vec4<f32>(
        2.0 * x_fb / w - q.z,
        q.z - 2.0 * y_fb / h,
        (q.z - near) * far / (far - near),
        q.z,
    );
    out.depth_m = q.z;
    out.tile = inst.tile;
    return out;
}

@fragment
fn fs(in: VsOut) -> @location(0) vec4<f32> {
    let x = in.clip.x - in.tile.x;
    let y = in.clip.y - in.tile.y;
    if (x < 0.0 || y < 0.0 || x >= in.tile.z || y >= in.tile.w) {
        discard;
    }
    return vec4<f32>(in.depth_m, 0.0, 0.0, 0.0);
}
