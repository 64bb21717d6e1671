#version 450 core
// The global step's estimate (section 4.2): the change of E_color of every site and each
// of its 8 moves, assuming the cell moves with its site without changing shape, from the
// 3x3 neighbourhood of each pixel.  The same sums as vitrail._optimize._estimate_moves,
// gathered per site (8 invocations a site, one a move) instead of scattered per pixel,
// so no floating-point atomics are needed; then the best move of each site.  Only the
// best move and its gain come back to the CPU.  Like the CPU's, the scan adds in single
// precision (an estimate needs no more); the recolouring term of the paper's rule, a
// difference of large sums, is taken in double.
layout(local_size_x = 8, local_size_y = 8) in;
#include "common"

layout(std430, binding = 6) writeonly buffer Best { int best[]; };
layout(std430, binding = 7) writeonly buffer Gain { double gain[]; };

uniform int count;
uniform int radius;   // reach + 1: a pixel a cell can take is within one pixel of it

shared double dE[8][8];

// Squared error, per unit weight, of pixel colour r against cell m's colour.
float sqf(vec3 r, int m) {
    vec3 d = r - vec3(load3(m, true));
    return dot(d, d);
}
shared bool ok[8][8];

void main() {
    int j = int(gl_LocalInvocationID.x);
    int k = int(gl_LocalInvocationID.y);
    int i = int(gl_WorkGroupID.x) * 8 + k;
    bool live = i < count;
    float acc = 0.0;
    double recolor = 0.0;
    bool valid = false;
    if (live) {
        ivec2 s = sites[i];
        ivec2 d = MOVES[j];
        ivec2 t = s + d;
        valid = inside(t);
        dvec3 cnew64 = color_at(clamp(t, ivec2(0), size - 1));
        vec3 cnew = vec3(cnew64);
        ivec2 lo = max(s - radius, ivec2(0));
        ivec2 hi = min(s + radius, size - 1);
        for (int y = lo.y; y <= hi.y; ++y) {
            for (int x = lo.x; x <= hi.x; ++x) {
                ivec2 p = ivec2(x, y);
                int own = texelFetch(labels, p, 0).r - 1;
                int src = label_at(p - d);   // p joins src's cell when src moves by d
                bool enter = src == i && own != i;
                bool leave = own == i && src != i && src >= 0;
                if (!enter && !leave) continue;
                vec4 texel = texelFetch(reference, p, 0);
                float w = texel.a;
                vec3 r = CHANNELS == 1 ? vec3(texel.r, 0.0, 0.0) : texel.rgb;
                if (RULE_PAPER == 0) {
                    // p goes from own to src: the same change whichever of the two moves.
                    acc += w * sqf(r, src) - w * sqf(r, own);
                } else if (enter) {
                    acc += w * dot(r - cnew, r - cnew) - w * sqf(r, own);
                } else {
                    acc += w * (sqf(r, src) - dot(r - cnew, r - cnew));
                }
            }
        }
        if (RULE_PAPER == 1) {
            // The moved site takes the colour under its new pixel, for its whole cell.
            recolor = energy_with(W[i], load3(i, false), Q[i], cnew64) - cell_e[i];
        }
    }
    dE[k][j] = double(acc) + recolor;
    ok[k][j] = valid;
    barrier();
    if (live && j == 0) {
        int b = -1;
        for (int m = 0; m < 8; ++m) {
            if (ok[k][m] && (b < 0 || dE[k][m] < dE[k][b])) b = m;
        }
        best[i] = b;
        gain[i] = b >= 0 ? dE[k][b] : 0.0;
    }
}
