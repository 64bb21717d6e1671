#version 450 core
// Per-cell sums W, S, Q, colours and energies from the labels: one invocation per site,
// gathering the pixels of its cell from a window around it (no atomics, so the sums
// come out in the same order every run).  The window's radius is the reach: no pixel is
// farther than that from its own site.  Each cell's own radius (its farthest pixel, in
// whole pixels, Chebyshev) is kept for the estimate's window.
layout(local_size_x = 64) in;
#include "common"

layout(std430, binding = 8) writeonly buffer Radius { int cell_radius[]; };

uniform int count;
uniform int radius;

void main() {
    int i = int(gl_GlobalInvocationID.x);
    if (i >= count) return;
    ivec2 s = sites[i];
    ivec2 lo = max(s - radius, ivec2(0));
    ivec2 hi = min(s + radius, size - 1);
    double w_sum = 0.0, q_sum = 0.0;
    dvec3 s_sum = dvec3(0.0);
    int far = 0;
    for (int y = lo.y; y <= hi.y; ++y) {
        for (int x = lo.x; x <= hi.x; ++x) {
            ivec2 p = ivec2(x, y);
            if (texelFetch(labels, p, 0).r != i + 1) continue;
            far = max(far, max(abs(x - s.x), abs(y - s.y)));
            double w = weight_at(p);
            dvec3 r = color_at(p);
            dvec3 wc = w * r;
            w_sum += w;
            s_sum += wc;
            q_sum += dot(wc, r);
        }
    }
    cell_radius[i] = far;
    W[i] = w_sum;
    store_S(i, s_sum);
    Q[i] = q_sum;
    dvec3 site_color = color_at(s);
    dvec3 c = (RULE_PAPER == 0 && w_sum > 0.0) ? s_sum / w_sum : site_color;
    store_color(i, c);
    cell_e[i] = cell_energy(w_sum, s_sum, q_sum, c);
}
