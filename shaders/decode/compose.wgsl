// The primitives of a decoded frame, as travatar_core's compose_posed with
// the identity pose (the head pose is the avatar's model matrix) followed by
// the marcher's LocalMap and padded box (src/render/upload.rs, Prim of
// shaders/types.wgsl): per primitive, the anchor triangle's barycentric
// point and tangent frame [t b n] (primitives/frame.rs), then
//   position = p_mesh + 0.01 dpos,  rotation = R_mesh rodrigues(0.01 drot),
//   scale = base exp(0.01 dscale)   (primitives/compose.rs),
// map y = diag(scale) R^T (x - position), box = position +- |R diag(1/scale)| 1.
//
// params: [0] n_prim, [1] n_mesh, [2] base scale (f32 bits).
// anchors: 10 words per primitive: 3 vertex indices (u32 bits),
// barycentric xyz, uv1 - uv0, uv2 - uv0.

@group(0) @binding(0) var<storage, read> p: array<i32>;
@group(0) @binding(1) var<storage, read> anchors: array<f32>;
@group(0) @binding(2) var<storage, read> vertices: array<f32>;
@group(0) @binding(3) var<storage, read> deltas: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

// Below this squared length a direction is undefined (frame.rs TINY).
const TINY: f32 = 1e-24;

fn vertex(i: u32) -> vec3<f32> {
    return vec3<f32>(vertices[3u * i], vertices[3u * i + 1u], vertices[3u * i + 2u]);
}

fn finite3(v: vec3<f32>) -> bool {
    let a = abs(v);
    return max(max(a.x, a.y), a.z) <= 3.402823e38;
}

// glam's any_orthonormal_vector (Pixar's ONB).
fn orthonormal(n: vec3<f32>) -> vec3<f32> {
    let s = select(-1.0, 1.0, n.z >= 0.0);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    return vec3<f32>(b, s + n.y * n.y * a, -n.y);
}

// frame.rs tangent_frame, degenerate cases included.
fn tangent_frame(p0: vec3<f32>, p1: vec3<f32>, p2: vec3<f32>, uv01: vec2<f32>, uv02: vec2<f32>) -> mat3x3<f32> {
    let v01 = p1 - p0;
    let v02 = p2 - p0;
    let det = uv01.x * uv02.y - uv01.y * uv02.x;
    var t = vec3<f32>(0.0);
    if det != 0.0 && abs(det) <= 3.402823e38 {
        t = (v01 * uv02.y - v02 * uv01.y) / det;
    }
    if dot(t, t) <= TINY || !finite3(t) {
        t = v01;
    }
    let n = cross(v01, v02);
    let n_ok = dot(n, n) > TINY && finite3(n);
    let t_ok = dot(t, t) > TINY;
    if n_ok {
        let nn = normalize(n);
        var tt = t - nn * dot(nn, t);
        if dot(tt, tt) <= TINY * max(dot(t, t), 1.0) || !finite3(tt) {
            tt = orthonormal(nn);
        }
        let tu = normalize(tt);
        return mat3x3<f32>(tu, cross(nn, tu), nn);
    }
    if t_ok {
        let tu = normalize(t);
        let nn = orthonormal(tu);
        return mat3x3<f32>(tu, cross(nn, tu), nn);
    }
    return mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
}

// compose.rs rodrigues, with its Taylor branch near 0.
fn rodrigues(r: vec3<f32>) -> mat3x3<f32> {
    let a2 = dot(r, r);
    var s: f32;
    var c: f32;
    if a2 < 1e-6 {
        s = 1.0 - a2 / 6.0 + a2 * a2 / 120.0;
        c = 0.5 - a2 / 24.0 + a2 * a2 / 720.0;
    } else {
        let a = sqrt(a2);
        s = sin(a) / a;
        c = (1.0 - cos(a)) / a2;
    }
    let k = mat3x3<f32>(vec3<f32>(0.0, r.z, -r.y), vec3<f32>(-r.z, 0.0, r.x), vec3<f32>(r.y, -r.x, 0.0));
    let i3 = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    return i3 + k * s + (k * k) * c;
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = flat_index(gid, nw);
    let n = u32(p[0]);
    if i >= n {
        return;
    }
    let a = 10u * i;
    let n_mesh = u32(p[1]);
    let i0 = min(bitcast<u32>(anchors[a]), n_mesh - 1u);
    let i1 = min(bitcast<u32>(anchors[a + 1u]), n_mesh - 1u);
    let i2 = min(bitcast<u32>(anchors[a + 2u]), n_mesh - 1u);
    let bary = vec3<f32>(anchors[a + 3u], anchors[a + 4u], anchors[a + 5u]);
    let uv01 = vec2<f32>(anchors[a + 6u], anchors[a + 7u]);
    let uv02 = vec2<f32>(anchors[a + 8u], anchors[a + 9u]);
    let p0 = vertex(i0);
    let p1 = vertex(i1);
    let p2 = vertex(i2);
    let frame = tangent_frame(p0, p1, p2, uv01, uv02);
    let d = vec3<f32>(deltas[i], deltas[n + i], deltas[2u * n + i]);
    let r = vec3<f32>(deltas[3u * n + i], deltas[4u * n + i], deltas[5u * n + i]);
    let ls = vec3<f32>(deltas[6u * n + i], deltas[7u * n + i], deltas[8u * n + i]);
    let position = bary.x * p0 + bary.y * p1 + bary.z * p2 + 0.01 * d;
    let rotation = frame * rodrigues(0.01 * r);
    let scale = bitcast<f32>(p[2]) * exp(0.01 * ls);
    // a = diag(scale) R^T: row j is scale_j times column j of R.
    let rows = mat3x3<f32>(rotation[0] * scale.x, rotation[1] * scale.y, rotation[2] * scale.z);
    let o = 20u * i;
    for (var j = 0u; j < 3u; j++) {
        let row = rows[j];
        out[o + 4u * j] = row.x;
        out[o + 4u * j + 1u] = row.y;
        out[o + 4u * j + 2u] = row.z;
        out[o + 4u * j + 3u] = -dot(row, position);
    }
    // a^-1 = R diag(1 / scale); the box as bvh.rs aabb pads it.
    let half = (abs(rotation[0]) / scale.x + abs(rotation[1]) / scale.y + abs(rotation[2]) / scale.z)
        * (1.0 + 1e-5) + vec3<f32>(1e-6);
    let lo = position - half;
    let hi = position + half;
    out[o + 12u] = lo.x;
    out[o + 13u] = lo.y;
    out[o + 14u] = lo.z;
    out[o + 15u] = 0.0;
    out[o + 16u] = hi.x;
    out[o + 17u] = hi.y;
    out[o + 18u] = hi.z;
    out[o + 19u] = 0.0;
}
