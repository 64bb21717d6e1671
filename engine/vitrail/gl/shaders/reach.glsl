#version 450 core
// How far the pixels are from the sites that won them: the largest squared distance,
// and whether some pixel got no site at all.  The cone quads are only big enough when
// that distance is within them (then every pixel's nearest site was drawn there).
layout(local_size_x = 16, local_size_y = 16) in;

layout(binding = 0) uniform isampler2D labels;   // id = index + 1, 0 = none
layout(std430, binding = 0) readonly buffer Sites { ivec2 sites[]; };
layout(std430, binding = 1) buffer Reach { uint max_d2; uint uncovered; };
uniform ivec2 size;

shared uint group_max;
shared uint group_none;

void main() {
    if (gl_LocalInvocationIndex == 0) { group_max = 0u; group_none = 0u; }
    barrier();
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (all(lessThan(p, size))) {
        int id = texelFetch(labels, p, 0).r;
        if (id == 0) {
            atomicOr(group_none, 1u);
        } else {
            ivec2 d = p - sites[id - 1];
            atomicMax(group_max, uint(d.x * d.x + d.y * d.y));
        }
    }
    barrier();
    if (gl_LocalInvocationIndex == 0) {
        atomicMax(max_d2, group_max);
        atomicOr(uncovered, group_none);
    }
}
