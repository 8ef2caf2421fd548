// travatar: the MVP ray marcher, one fullscreen-triangle fragment per pixel
// and avatar, blended premultiplied over the view target
// (`out = rgb + (1 - A) dst`: blend One, OneMinusSrcAlpha).
//
// It follows the CPU reference marcher (crates/core/src/raymarch) rule for
// rule, so that its samples coincide with the reference's:
// - the ray starts at the camera centre, in model space, with a unit
//   direction; t is in model units; only the cube [-1, 1]^3 is marched
//   (slab test, t >= 0);
// - samples sit at t = k dt, integer k (a grid from the ray origin);
// - at each sample the primitives whose (padded, axis-aligned) box interval
//   holds t are visited in increasing primitive index; a primitive counts
//   when every |y_i| < 1, y = diag(scale) R^T (x - position);
// - RGBA is trilinear, clamp-to-edge, voxel k's centre at ((k + 0.5)/M)*2-1,
//   layout [n_prim][z][y][x][rgba]; alpha *= exp(-8 sum |y_i|^8);
// - Accum::step: new = A + a dt; c = min(new, 1) - A; rgb += rgb_s c;
//   A += c; the ray ends at A = 1.
// The scene's depth buffer (reverse-z) ends the ray where an opaque surface is.
// Candidates come from the screen tiles (16 x 16 pixels) built by bin.wgsl:
// per ray, the tile's primitives whose padded box the ray crosses within the
// marched range are kept in index order (up to MAX_HITS).
// KNOWN ISSUE: a ray with more than MAX_HITS candidates (or a tile whose list
// overflowed) falls back to visiting every primitive at every step. In the
// tests that path runs only for a few grazing rays (about 18 of 7680 pixels
// of demo_head(16, 4)) and matches; forced for every ray (MAX_HITS = 2) it
// did NOT match the reference on lavapipe, cause not found yet. A windowed
// gather (halving the t range until it fits) was tried and showed the same
// symptom, which points at the brute-force visit itself.

struct March {
    clip_from_model: mat4x4<f32>,
    model_from_view: mat4x4<f32>,
    view_from_clip: mat4x4<f32>,
    // Camera centre in model space (w unused).
    origin: vec4<f32>,
    // Viewport origin and size in target pixels.
    viewport: vec4<f32>,
    n_prim: u32,
    m: u32,
    tiles_x: u32,
    tiles_y: u32,
    dt: f32,
    capacity: u32,
    _pad0: u32,
    _pad1: u32,
}

// y = (dot(row0.xyz, x) + row0.w, ...); lo/hi: the padded model-space box.
struct Prim {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
    lo: vec4<f32>,
    hi: vec4<f32>,
}

@group(0) @binding(0) var<uniform> u: March;
#ifdef MULTISAMPLED
@group(0) @binding(1) var depth_tex: texture_depth_multisampled_2d;
#else
@group(0) @binding(1) var depth_tex: texture_depth_2d;
#endif
@group(1) @binding(0) var<storage, read> prims: array<Prim>;
@group(1) @binding(1) var<storage, read> voxels: array<vec4<f32>>;
@group(2) @binding(0) var<storage, read> tile_offsets: array<u32>;
@group(2) @binding(1) var<storage, read> tile_list: array<u32>;

const TILE: u32 = 16u;
const MAX_HITS: u32 = 64u;
const FAR: f32 = 3.0e38;

struct Vout {
    @builtin(position) pos: vec4<f32>,
}

@vertex
fn vertex(@builtin(vertex_index) i: u32) -> Vout {
    // One triangle covering the viewport.
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var o: Vout;
    o.pos = vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
    return o;
}

fn safe_recip(d: vec3<f32>) -> vec3<f32> {
    var r: vec3<f32>;
    for (var k = 0; k < 3; k++) {
        if abs(d[k]) < 1e-30 {
            r[k] = select(-1e30, 1e30, d[k] >= 0.0);
        } else {
            r[k] = 1.0 / d[k];
        }
    }
    return r;
}

// (t0, t1) of the ray in the box; t0 > t1 when it misses.
fn slab(o: vec3<f32>, inv: vec3<f32>, lo: vec3<f32>, hi: vec3<f32>) -> vec2<f32> {
    let a = (lo - o) * inv;
    let b = (hi - o) * inv;
    let mn = min(a, b);
    let mx = max(a, b);
    return vec2<f32>(max(max(mn.x, mn.y), mn.z), min(min(mx.x, mx.y), mx.z));
}

fn local(p: u32, x: vec3<f32>) -> vec3<f32> {
    let q = prims[p];
    return vec3<f32>(
        dot(q.row0.xyz, x) + q.row0.w,
        dot(q.row1.xyz, x) + q.row1.w,
        dot(q.row2.xyz, x) + q.row2.w,
    );
}

fn voxel(p: u32, m: u32, x: u32, y: u32, z: u32) -> vec4<f32> {
    return voxels[((p * m + z) * m + y) * m + x];
}

fn trilinear(p: u32, y: vec3<f32>) -> vec4<f32> {
    let m = u.m;
    let hi = f32(m - 1u);
    let f = clamp((y + 1.0) * 0.5 * f32(m) - 0.5, vec3<f32>(0.0), vec3<f32>(hi));
    let i0 = min(vec3<u32>(f), vec3<u32>(m - 1u));
    let i1 = min(i0 + 1u, vec3<u32>(m - 1u));
    let fr = f - vec3<f32>(i0);
    let g = 1.0 - fr;
    return voxel(p, m, i0.x, i0.y, i0.z) * (g.x * g.y * g.z)
        + voxel(p, m, i1.x, i0.y, i0.z) * (fr.x * g.y * g.z)
        + voxel(p, m, i0.x, i1.y, i0.z) * (g.x * fr.y * g.z)
        + voxel(p, m, i1.x, i1.y, i0.z) * (fr.x * fr.y * g.z)
        + voxel(p, m, i0.x, i0.y, i1.z) * (g.x * g.y * fr.z)
        + voxel(p, m, i1.x, i0.y, i1.z) * (fr.x * g.y * fr.z)
        + voxel(p, m, i0.x, i1.y, i1.z) * (g.x * fr.y * fr.z)
        + voxel(p, m, i1.x, i1.y, i1.z) * (fr.x * fr.y * fr.z);
}

fn fade(y: vec3<f32>) -> f32 {
    let y2 = y * y;
    let y4 = y2 * y2;
    let y8 = y4 * y4;
    return exp(-8.0 * (y8.x + y8.y + y8.z));
}

var<private> acc_rgb: vec3<f32>;
var<private> acc_a: f32;

// One primitive at one sample point; true once the ray is opaque.
fn visit(p: u32, x: vec3<f32>) -> bool {
    let y = local(p, x);
    if max(max(abs(y.x), abs(y.y)), abs(y.z)) >= 1.0 {
        return false;
    }
    let s = trilinear(p, y);
    let alpha = s.w * fade(y);
    let new_a = acc_a + alpha * u.dt;
    var c: f32;
    if new_a >= 1.0 {
        c = 1.0 - acc_a;
        acc_a = 1.0;
    } else {
        acc_a = new_a;
        c = alpha * u.dt;
    }
    acc_rgb += s.xyz * c;
    return acc_a >= 1.0;
}

var<private> hit_prim: array<u32, MAX_HITS>;
var<private> hit_in: array<f32, MAX_HITS>;
var<private> hit_out: array<f32, MAX_HITS>;

@fragment
fn fragment(in: Vout) -> @location(0) vec4<f32> {
    acc_rgb = vec3<f32>(0.0);
    acc_a = 0.0;
    let px = in.pos.xy - u.viewport.xy;
    let ndc = vec2<f32>(px.x / u.viewport.z * 2.0 - 1.0, 1.0 - px.y / u.viewport.w * 2.0);
    let pv = u.view_from_clip * vec4<f32>(ndc, 1.0, 1.0);
    let dir = normalize((u.model_from_view * vec4<f32>(pv.xyz / pv.w, 0.0)).xyz);
    let o = u.origin.xyz;
    let inv = safe_recip(dir);
    let cube = slab(o, inv, vec3<f32>(-1.0), vec3<f32>(1.0));
    let t0 = max(cube.x, 0.0);
    var t1 = cube.y;
    if cube.x > cube.y || t0 > t1 {
        return vec4<f32>(0.0);
    }
    // The opaque scene: reverse-z depth 0 is infinitely far.
    let d = textureLoad(depth_tex, vec2<i32>(in.pos.xy), 0);
    if d > 0.0 {
        let ph = u.view_from_clip * vec4<f32>(ndc, d, 1.0);
        let pm = (u.model_from_view * vec4<f32>(ph.xyz / ph.w, 1.0)).xyz;
        t1 = min(t1, dot(pm - o, dir));
        if t0 > t1 {
            return vec4<f32>(0.0);
        }
    }

    // Candidates of this pixel's tile, sorted by primitive index.
    let tile = (u32(px.x) / TILE) + (u32(px.y) / TILE) * u.tiles_x;
    let start = tile_offsets[tile];
    let end = tile_offsets[tile + 1u];
    var n = 0u;
    var overflow = end > u.capacity;
    if !overflow {
        for (var i = start; i < end; i++) {
            let p = tile_list[i];
            let h = slab(o, inv, prims[p].lo.xyz, prims[p].hi.xyz);
            let a = max(h.x, t0);
            let b = min(h.y, t1);
            if h.x <= h.y && a <= b {
                if n == MAX_HITS {
                    overflow = true;
                    break;
                }
                var j = n;
                while j > 0u && hit_prim[j - 1u] > p {
                    hit_prim[j] = hit_prim[j - 1u];
                    hit_in[j] = hit_in[j - 1u];
                    hit_out[j] = hit_out[j - 1u];
                    j--;
                }
                hit_prim[j] = p;
                hit_in[j] = a;
                hit_out[j] = b;
                n++;
            }
        }
    }

    let dt = u.dt;
    if overflow {
        // Too many candidates for the list: every primitive at every step
        // (slow, same result: the inside test is what decides).
        var k = ceil(t0 / dt);
        loop {
            let t = k * dt;
            if t > t1 {
                break;
            }
            let x = o + dir * t;
            for (var p = 0u; p < u.n_prim; p++) {
                if visit(p, x) {
                    return vec4<f32>(acc_rgb, acc_a);
                }
            }
            k += 1.0;
        }
        return vec4<f32>(acc_rgb, acc_a);
    }
    if n == 0u {
        return vec4<f32>(0.0);
    }
    var first = FAR;
    for (var i = 0u; i < n; i++) {
        first = min(first, hit_in[i]);
    }
    var k = ceil(first / dt);
    loop {
        let t = k * dt;
        if t > t1 {
            break;
        }
        let x = o + dir * t;
        var live = false;
        var next_in = FAR;
        for (var i = 0u; i < n; i++) {
            if hit_in[i] <= t && hit_out[i] >= t {
                live = true;
                if visit(hit_prim[i], x) {
                    return vec4<f32>(acc_rgb, acc_a);
                }
            } else if hit_in[i] > t {
                next_in = min(next_in, hit_in[i]);
            }
        }
        if !live {
            if next_in == FAR {
                break;
            }
            k = max(k + 1.0, ceil(next_in / dt));
            continue;
        }
        k += 1.0;
    }
    return vec4<f32>(acc_rgb, acc_a);
}
