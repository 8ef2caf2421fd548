// out[m, n] = alpha sum_k A[m, k] B'[k, n] + beta C[m, n]: one invocation
// per output, n fastest, so a workgroup reads consecutive columns of
// B [K, N] (or rows of B [N, K] when transposed).
//
// params: [0] M, [1] K, [2] N, [3] trans_b, [4] alpha, [5] beta (f32 bits),
//         [6] has C, [7] C row stride, [8] C column stride.

@group(0) @binding(0) var<storage, read> p: array<i32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> c: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = i32(flat_index(gid, nw));
    let m = p[0];
    let k = p[1];
    let n = p[2];
    if i >= m * n {
        return;
    }
    let row = i / n;
    let col = i % n;
    var acc = 0.0;
    if p[3] != 0 {
        for (var j = 0; j < k; j++) {
            acc += a[row * k + j] * w[col * k + j];
        }
    } else {
        for (var j = 0; j < k; j++) {
            acc += a[row * k + j] * w[j * n + col];
        }
    }
    var r = bitcast<f32>(p[4]) * acc;
    if p[6] != 0 {
        r += bitcast<f32>(p[5]) * c[row * p[7] + col * p[8]];
    }
    out[i] = r;
}
