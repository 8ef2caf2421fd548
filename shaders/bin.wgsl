// travatar: screen-tile binning of one avatar's primitives for one view, the
// marcher's acceleration structure (raymarch.wgsl reads it). Three passes:
// `count` (per primitive: the TILE x TILE-pixel tiles its projected box covers,
// counted with atomics), `scan` (one workgroup: exclusive prefix sum of the
// counts into offsets; the counts become fill cursors) and `fill` (per
// primitive: its index into each covered tile's range). The order inside a
// tile is arbitrary; the marcher sorts each ray's candidates by index.
// A tile whose range ends past `capacity` is marked by offsets[tile + 1] >
// capacity and its rays take every primitive as a candidate (still marched
// in windows, see raymarch.wgsl).

#import travatar::types::{March, Prim, TILE}

@group(0) @binding(0) var<uniform> u: March;
@group(0) @binding(1) var<storage, read_write> counts: array<atomic<u32>>;
@group(0) @binding(2) var<storage, read_write> offsets: array<u32>;
@group(0) @binding(3) var<storage, read_write> list: array<u32>;
@group(0) @binding(4) var<storage, read_write> rects: array<vec4<u32>>;
@group(1) @binding(0) var<storage, read> prims: array<Prim>;

// Inclusive tile rectangle (x0, y0, x1, y1) of primitive p; x0 > x1 when empty.
fn tile_rect(p: u32) -> vec4<u32> {
    let lo = prims[p].lo.xyz;
    let hi = prims[p].hi.xyz;
    var mn = vec2<f32>(3.0e38);
    var mx = vec2<f32>(-3.0e38);
    var behind = false;
    for (var c = 0u; c < 8u; c++) {
        let x = vec3<f32>(
            select(lo.x, hi.x, (c & 1u) != 0u),
            select(lo.y, hi.y, (c & 2u) != 0u),
            select(lo.z, hi.z, (c & 4u) != 0u),
        );
        let q = u.clip_from_model * vec4<f32>(x, 1.0);
        if q.w <= 1e-6 {
            behind = true;
        } else {
            let ndc = q.xy / q.w;
            let s = vec2<f32>((ndc.x + 1.0) * 0.5 * u.viewport.z, (1.0 - ndc.y) * 0.5 * u.viewport.w);
            mn = min(mn, s);
            mx = max(mx, s);
        }
    }
    let last = vec2<f32>(f32(u.tiles_x - 1u), f32(u.tiles_y - 1u));
    if behind {
        // A corner behind the camera: conservatively the whole view.
        return vec4<u32>(0u, 0u, u.tiles_x - 1u, u.tiles_y - 1u);
    }
    // One pixel of slack against rounding.
    let tile = f32(TILE);
    let a = floor((mn - 1.0) / tile);
    let b = floor((mx + 1.0) / tile);
    if b.x < 0.0 || b.y < 0.0 || a.x > last.x || a.y > last.y {
        return vec4<u32>(1u, 1u, 0u, 0u);
    }
    let a2 = clamp(a, vec2<f32>(0.0), last);
    let b2 = clamp(b, vec2<f32>(0.0), last);
    return vec4<u32>(u32(a2.x), u32(a2.y), u32(b2.x), u32(b2.y));
}

@compute @workgroup_size(64)
fn count(@builtin(global_invocation_id) id: vec3<u32>) {
    let p = id.x;
    if p >= u.n_prim {
        return;
    }
    let r = tile_rect(p);
    rects[p] = r;
    if r.x > r.z {
        return;
    }
    for (var ty = r.y; ty <= r.w; ty++) {
        for (var tx = r.x; tx <= r.z; tx++) {
            atomicAdd(&counts[ty * u.tiles_x + tx], 1u);
        }
    }
}

var<workgroup> partial: array<u32, 256>;

@compute @workgroup_size(256)
fn scan(@builtin(local_invocation_index) lid: u32) {
    let n = u.tiles_x * u.tiles_y;
    let per = (n + 255u) / 256u;
    let begin = min(lid * per, n);
    let end = min(begin + per, n);
    var s = 0u;
    for (var i = begin; i < end; i++) {
        s += atomicLoad(&counts[i]);
    }
    partial[lid] = s;
    workgroupBarrier();
    for (var off = 1u; off < 256u; off <<= 1u) {
        var v = partial[lid];
        if lid >= off {
            v += partial[lid - off];
        }
        workgroupBarrier();
        partial[lid] = v;
        workgroupBarrier();
    }
    var base = 0u;
    if lid > 0u {
        base = partial[lid - 1u];
    }
    for (var i = begin; i < end; i++) {
        let c = atomicLoad(&counts[i]);
        offsets[i] = base;
        atomicStore(&counts[i], base);
        base += c;
    }
    if lid == 255u {
        offsets[n] = partial[255];
    }
}

@compute @workgroup_size(64)
fn fill(@builtin(global_invocation_id) id: vec3<u32>) {
    let p = id.x;
    if p >= u.n_prim {
        return;
    }
    let r = rects[p];
    if r.x > r.z {
        return;
    }
    for (var ty = r.y; ty <= r.w; ty++) {
        for (var tx = r.x; tx <= r.z; tx++) {
            let slot = atomicAdd(&counts[ty * u.tiles_x + tx], 1u);
            if slot < u.capacity {
                list[slot] = p;
            }
        }
    }
}
