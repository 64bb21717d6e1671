#version 450 core
// The local step (section 4.3) for a group of sites whose neighbourhoods do not overlap,
// all evaluated at once, with the exact change of E_color of each of their 8 moves.
//
// The paper draws, for the site S being moved, the Voronoi image of all sites but S and
// then S's cone at each of its 8 new positions into the stencil bits.  Here the image of
// "all sites but the pixel's owner" is drawn once for every pixel (the second-nearest
// labels), which holds that image for every S at once: a pixel of S goes to its second-
// nearest site when S moves away, a pixel of another cell goes to S when S's moved cone
// wins against its owner.  Keys are (squared distance, index) in integers, the engine's
// tie rule, so the new cells are exact, and the sums are kept in doubles.
//
// Four passes over a group (PASS 0 to 3):
//   0 evaluate: one invocation per (site, move); the best move and its gain per site.
//   1 mark: each site that would move writes, with atomicMin, its group slot into every
//     cell it would change (its own and those it trades pixels with).
//   2 check: a site whose window holds a cell marked by an earlier slot is stale (its
//     evaluation read a cell that an earlier move changes).
//   3 apply: the sites before the first stale slot (``limit``, found by the CPU) that gain
//     commit their move: sums, energies, colour, position, occupancy.  The rest of the
//     group is evaluated again, from the new state, before any later group.
// Exactly what moving the sites one after the other, in slot order, gives: the CPU's
// compiled local step, which takes the same sites in the same order.
#include "common"

layout(binding = 2) uniform isampler2D second;              // nearest other site's id
layout(binding = 0, r32i) uniform iimage2D occupied;        // id of the site on a pixel
layout(std430, binding = 6) readonly buffer Group { int group[]; };
layout(std430, binding = 7) buffer Outcome { ivec2 outcome[]; };  // (best move, status)
layout(std430, binding = 8) buffer Gain { double gain[]; };
layout(std430, binding = 9) buffer FirstMod { int first_mod[]; };
layout(std430, binding = 10) buffer Active { int next_active[]; };
layout(std430, binding = 11) buffer Moved { ivec2 moved_sites[]; };

uniform int count;       // sites in the group
uniform int radius;      // window: reach + 3 holds every pixel a move can trade
uniform double threshold;
uniform double tie;      // pass 0: moves this close to the best count as equal
uniform int limit;       // pass 3: slots from here on are evaluated again

const int NONE = 0, TAKE = 1, STALE = 2, APPLIED = 3;
const int MAX_PARTNERS = 32;

// Sums traded by one move: the moving cell's and each partner cell's (with its sign).
double acc_w;
dvec3 acc_s;
double acc_q;
int partners;
bool overflow;
int partner[MAX_PARTNERS];
double part_w[MAX_PARTNERS];
dvec3 part_s[MAX_PARTNERS];
double part_q[MAX_PARTNERS];

// The cell that pixel p belongs to after site s moves to t, given it belongs to ``own``.
int owner_after(ivec2 p, int own, int s, ivec2 t) {
    int other = own == s ? texelFetch(second, p, 0).r - 1 : own;
    if (other < 0) return s;  // no other site within reach: nobody can take p from s
    ivec2 a = p - t;
    ivec2 b = p - sites[other];
    int da = a.x * a.x + a.y * a.y;
    int db = b.x * b.x + b.y * b.y;
    return (da < db || (da == db && s < other)) ? s : other;
}

// Scan s's window for the pixels that change cell when s moves to t.  With ``mark``,
// write ``slot`` into the cells that would change; else add up what they trade.
void scan(int s, ivec2 t, bool mark, int slot) {
    acc_w = 0.0; acc_s = dvec3(0.0); acc_q = 0.0;
    partners = 0;
    overflow = false;
    ivec2 c = sites[s];
    ivec2 lo = max(c - radius, ivec2(0));
    ivec2 hi = min(c + radius, size - 1);
    for (int y = lo.y; y <= hi.y; ++y) {
        for (int x = lo.x; x <= hi.x; ++x) {
            ivec2 p = ivec2(x, y);
            int own = texelFetch(labels, p, 0).r - 1;
            int now = owner_after(p, own, s, t);
            if (now == own) continue;
            int other = own == s ? now : own;   // the cell s trades p with
            if (mark) {
                atomicMin(first_mod[other], slot);
                continue;
            }
            // Joining pixels add to s, leaving ones subtract; the partner gets the opposite.
            double sign = own == s ? -1.0 : 1.0;
            double w = weight_at(p);
            dvec3 r = color_at(p);
            dvec3 wc = w * r;
            double q = dot(wc, r);
            acc_w += sign * w;
            acc_s += sign * wc;
            acc_q += sign * q;
            int k = 0;
            while (k < partners && partner[k] != other) ++k;
            if (k == partners) {
                if (partners == MAX_PARTNERS) { overflow = true; continue; }
                partner[k] = other;
                part_w[k] = 0.0; part_s[k] = dvec3(0.0); part_q[k] = 0.0;
                ++partners;
            }
            part_w[k] -= sign * w;
            part_s[k] -= sign * wc;
            part_q[k] -= sign * q;
        }
    }
}

// Change of E_color of the scanned move (s to t), from the sums before and after.
double energy_change(int s, ivec2 t) {
    dvec3 cs = color_at(t);
    double d = cell_energy(W[s] + acc_w, load3(s, false) + acc_s, Q[s] + acc_q, cs) - cell_e[s];
    for (int k = 0; k < partners; ++k) {
        int o = partner[k];
        double e = cell_energy(W[o] + part_w[k], load3(o, false) + part_s[k], Q[o] + part_q[k],
                               load3(o, true));
        d += e - cell_e[o];
    }
    return d;
}

bool can_move_to(ivec2 t) { return inside(t) && imageLoad(occupied, t).r == 0; }

#if PASS == 0
layout(local_size_x = 8, local_size_y = 8) in;
shared double change[8][8];
shared bool valid[8][8];

void main() {
    int j = int(gl_LocalInvocationID.x);
    int k = int(gl_LocalInvocationID.y);
    int slot = int(gl_WorkGroupID.x) * 8 + k;
    bool live = slot < count;
    bool ok = false;
    double d = 0.0;
    if (live) {
        int s = group[slot];
        ivec2 t = sites[s] + MOVES[j];
        ok = can_move_to(t);
        if (ok) {
            scan(s, t, false, slot);
            ok = !overflow;
            d = energy_change(s, t);
        }
    }
    change[k][j] = d;
    valid[k][j] = ok;
    barrier();
    if (live && j == 0) {
        // The lowest direction within ``tie`` of the smallest change, as
        // vitrail._optimize.best_moves: the CPU, adding in another order, chooses alike.
        double low = 0.0;
        bool any_move = false;
        for (int m = 0; m < 8; ++m) {
            if (!valid[k][m]) continue;
            low = any_move ? min(low, change[k][m]) : change[k][m];
            any_move = true;
        }
        int b = -1;
        for (int m = 0; m < 8 && b < 0; ++m) {
            if (valid[k][m] && change[k][m] <= low + tie) b = m;
        }
        double g = b >= 0 ? change[k][b] : 0.0;
        outcome[slot] = ivec2(b, (b >= 0 && g < threshold) ? TAKE : NONE);
        gain[slot] = g;
    }
}
#endif

#if PASS == 1
layout(local_size_x = 64) in;

void main() {
    int slot = int(gl_GlobalInvocationID.x);
    if (slot >= count || outcome[slot].y != TAKE) return;
    int s = group[slot];
    atomicMin(first_mod[s], slot);
    scan(s, sites[s] + MOVES[outcome[slot].x], true, slot);
}
#endif

#if PASS >= 2
layout(local_size_x = 64) in;

// Whether a cell this site's evaluation depends on was changed by an earlier slot's move.
// It depends on the cells that can trade pixels with it, now or once an earlier move has
// changed a neighbourhood: a pixel p of cell o != s can join s only if
// |p - s| < |p - o| + 2 sqrt 2 (s moves by up to sqrt 2, and when o moves away the pixel
// goes to a site at most sqrt 2 farther than o was); a pixel of s can leave only to a
// second-nearest site t with |p - t| < |p - s| + 2 sqrt 2 likewise.
const float REACH_MARGIN = 2.0 * sqrt(2.0) + 0.01;

float distance_to(ivec2 p, int site) { return length(vec2(p - sites[site])); }

bool stale(int s, int slot) {
    if (first_mod[s] < slot) return true;
    ivec2 c = sites[s];
    ivec2 lo = max(c - radius, ivec2(0));
    ivec2 hi = min(c + radius, size - 1);
    for (int y = lo.y; y <= hi.y; ++y) {
        for (int x = lo.x; x <= hi.x; ++x) {
            ivec2 p = ivec2(x, y);
            int own = texelFetch(labels, p, 0).r - 1;
            int other = own == s ? texelFetch(second, p, 0).r - 1 : own;
            if (other < 0 || first_mod[other] >= slot) continue;
            float ds = distance_to(p, s), dt = distance_to(p, other);
            if (own == s ? dt < ds + REACH_MARGIN : ds < dt + REACH_MARGIN) return true;
        }
    }
    return false;
}

void commit(int s, int o, double w, dvec3 sum, double q, dvec3 paper_color) {
    W[o] = w;
    store_S(o, sum);
    Q[o] = q;
    cell_e[o] = cell_energy(w, sum, q, paper_color);
    next_active[o] = 1;
}

#if PASS == 2
void main() {
    int slot = int(gl_GlobalInvocationID.x);
    if (slot < count && stale(group[slot], slot)) outcome[slot].y = STALE;
}
#else
void main() {
    int slot = int(gl_GlobalInvocationID.x);
    if (slot >= limit || slot >= count) return;
    int s = group[slot];
    ivec2 best = outcome[slot];
    if (best.y != TAKE) return;
    ivec2 t = sites[s] + MOVES[best.x];
    scan(s, t, false, slot);
    // The same sums as the evaluation: the committed energies are the predicted ones.
    dvec3 cs = color_at(t);
    for (int k = 0; k < partners; ++k) {
        int o = partner[k];
        dvec3 co = load3(o, true);
        double w = W[o] + part_w[k];
        dvec3 sum = load3(o, false) + part_s[k];
        commit(s, o, w, sum, Q[o] + part_q[k], co);
        if (RULE_PAPER == 0) store_color(o, w > 0.0 ? sum / w : color_at(sites[o]));
    }
    double w = W[s] + acc_w;
    dvec3 sum = load3(s, false) + acc_s;
    commit(s, s, w, sum, Q[s] + acc_q, cs);
    store_color(s, (RULE_PAPER == 0 && w > 0.0) ? sum / w : cs);
    imageStore(occupied, sites[s], ivec4(0));
    imageStore(occupied, t, ivec4(s + 1));
    moved_sites[s] = t;
    outcome[slot].y = APPLIED;
}
#endif
#endif
