// One strided, broadcasting element-wise op over up to 8 axes:
// out[o] = f(a[ia], b[ib]) for every index of `shape`, each operand at its
// own offset and strides (0 to broadcast, negative to reverse). Copy with
// strides is Transpose, Slice and Concat. Op codes: ElementOp in
// src/gpu_decode/plan.rs.
//
// params: [0] count, [1] rank (the last `rank` of the 8 axes are walked),
//         [2] op, [3] alpha (f32 bits),
//         [4] a offset, [5] b offset, [6] out offset, [7] unused,
//         [8..16] shape, [16..24] a strides, [24..32] b strides,
//         [32..40] out strides.

@group(0) @binding(0) var<storage, read> p: array<i32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = flat_index(gid, nw);
    if i >= u32(p[0]) {
        return;
    }
    var rem = i;
    var ia = p[4];
    var ib = p[5];
    var io = p[6];
    for (var d = 7; d >= 8 - p[1]; d--) {
        let n = u32(p[8 + d]);
        let idx = i32(rem % n);
        rem = rem / n;
        ia += idx * p[16 + d];
        ib += idx * p[24 + d];
        io += idx * p[32 + d];
    }
    let x = a[ia];
    let y = b[ib];
    let alpha = bitcast<f32>(p[3]);
    var r: f32;
    switch p[2] {
        case 1: { r = x + y; }
        case 2: { r = x - y; }
        case 3: { r = x * y; }
        case 4: { r = x / y; }
        case 5: { r = select(alpha * x, x, x >= 0.0); }
        case 6: { r = max(x, 0.0); }
        default: { r = x; }
    }
    out[io] = r;
}
