#version 450 core
// The global step's estimate (section 4.2): the change of E_color of every site and each
// of its 8 moves, assuming the cell moves with its site without changing shape, from the
// 3x3 neighbourhood of each pixel (under the paper rule too, the cell keeps its colour, as
// in the paper; the local step accounts for the recolouring).  The same sums as vitrail._optimize._estimate_moves,
// gathered per site instead of scattered per pixel, so no floating-point atomics are
// needed: one work group a site, its invocations sharing the window (the cell plus one
// pixel, the cell's radius coming from cell_sums), then a fixed reduction tree, so the
// sums come out the same every run.  Then the best move of each site: only that and its
// gain come back to the CPU.  Like the CPU's, each pixel's change is a single-precision
// term computed exactly as numpy does (``precise``: no fused or reordered operations), and
// the terms are added in double, so the two differ only by the order of the additions.
layout(local_size_x = 64) in;
#include "common"

layout(std430, binding = 6) writeonly buffer Best { int best[]; };
layout(std430, binding = 7) writeonly buffer Gain { double gain[]; };
layout(std430, binding = 8) readonly buffer Radius { int cell_radius[]; };

uniform int count;
uniform double tie;     // moves this close to the best count as equal

shared double partial[8][64];

// w times the squared error of pixel colour r against cell m's colour, in single precision
// and in numpy's order: ((d0 d0 + d1 d1) + d2 d2), then times w.
float weighted_error(float w, vec3 r, int m) {
    precise vec3 d = r - vec3(load3(m, true));
    precise float e = d.x * d.x;
    if (CHANNELS == 3) {
        e = e + d.y * d.y;
        e = e + d.z * d.z;
    }
    precise float we = w * e;
    return we;
}

void main() {
    int i = int(gl_WorkGroupID.x);
    int lane = int(gl_LocalInvocationID.x);
    if (i >= count) return;  // the whole group leaves together
    ivec2 s = sites[i];
    int radius = cell_radius[i] + 1;  // a pixel the cell can take is next to it
    ivec2 lo = max(s - radius, ivec2(0));
    ivec2 hi = min(s + radius, size - 1);
    ivec2 extent = hi - lo + 1;
    double acc[8] = double[8](0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (int k = lane; k < extent.x * extent.y; k += 64) {
        ivec2 p = lo + ivec2(k % extent.x, k / extent.x);
        int own = texelFetch(labels, p, 0).r - 1;
        int src[8];
        bool any = false;
        for (int j = 0; j < 8; ++j) {
            src[j] = label_at(p - MOVES[j]);  // p joins src's cell when src moves by d_j
            any = any || ((src[j] == i) != (own == i) && src[j] >= 0);
        }
        if (!any) continue;
        vec4 texel = texelFetch(reference, p, 0);
        float w = texel.a;
        vec3 r = CHANNELS == 1 ? vec3(texel.r, 0.0, 0.0) : texel.rgb;
        float e_own = weighted_error(w, r, own);
        for (int j = 0; j < 8; ++j) {
            bool enter = src[j] == i && own != i;
            bool leave = own == i && src[j] != i && src[j] >= 0;
            // p goes from own to src: the same change whichever of the two moves.
            if (enter || leave) {
                precise float delta = weighted_error(w, r, src[j]) - e_own;
                acc[j] += double(delta);
            }
        }
    }
    for (int j = 0; j < 8; ++j) partial[j][lane] = acc[j];
    barrier();
    for (int half_size = 32; half_size > 0; half_size /= 2) {
        if (lane < half_size) {
            for (int j = 0; j < 8; ++j) partial[j][lane] += partial[j][lane + half_size];
        }
        barrier();
    }
    if (lane == 0) {
        // The lowest direction within ``tie`` of the smallest change, as
        // vitrail._optimize.best_moves: the CPU, adding in another order, chooses alike.
        double low = 0.0;
        bool any_move = false;
        for (int j = 0; j < 8; ++j) {
            if (!inside(s + MOVES[j])) continue;
            low = any_move ? min(low, partial[j][0]) : partial[j][0];
            any_move = true;
        }
        int b = -1;
        for (int j = 0; j < 8 && b < 0; ++j) {
            if (inside(s + MOVES[j]) && partial[j][0] <= low + tie) b = j;
        }
        best[i] = b;
        gain[i] = b >= 0 ? partial[b][0] : 0.0;
    }
}
