// Put before every decode kernel (src/gpu_decode/device.rs): the flat
// invocation index of a dispatch of 256-wide workgroups laid out as rows
// of up to 65535 groups (DecodeKernels' dispatch rule).

const WORKGROUP: u32 = 256u;

fn flat_index(gid: vec3<u32>, nw: vec3<u32>) -> u32 {
    return gid.y * nw.x * WORKGROUP + gid.x;
}
