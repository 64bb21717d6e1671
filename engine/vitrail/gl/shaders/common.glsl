// Shared by the optimiser's compute programs (included, not a program of its own).
// E_color (equation 1) from per-cell sums, as in vitrail._energy: for a cell with pixel
// weights w (alpha), W = sum w, S = sum w R, Q = sum w |R|^2, in doubles; its error for
// colour c is Q - 2 c.S + W |c|^2, and with its mean colour Q - |S|^2 / W.
// CHANNELS (1 or 3) and RULE_PAPER (0 or 1) are defined by the caller.

layout(binding = 0) uniform isampler2D labels;     // id = index + 1, 0 = none
layout(binding = 1) uniform sampler2D reference;   // rgb: colour (grey in r), a: weight
layout(std430, binding = 0) buffer Sites { ivec2 sites[]; };
layout(std430, binding = 1) buffer CellW { double W[]; };
layout(std430, binding = 2) buffer CellS { double S[]; };       // N * CHANNELS
layout(std430, binding = 3) buffer CellQ { double Q[]; };
layout(std430, binding = 4) buffer Colors { double colors[]; }; // N * CHANNELS
layout(std430, binding = 5) buffer CellE { double cell_e[]; };

uniform ivec2 size;

const ivec2 MOVES[8] = ivec2[8](ivec2(1, 0), ivec2(1, 1), ivec2(0, 1), ivec2(-1, 1),
                                ivec2(-1, 0), ivec2(-1, -1), ivec2(0, -1), ivec2(1, -1));

bool inside(ivec2 p) { return all(greaterThanEqual(p, ivec2(0))) && all(lessThan(p, size)); }

int label_at(ivec2 p) { return inside(p) ? texelFetch(labels, p, 0).r - 1 : -1; }

dvec3 color_at(ivec2 p) {
    dvec3 c = dvec3(texelFetch(reference, p, 0).rgb);
    return CHANNELS == 1 ? dvec3(c.x, 0.0, 0.0) : c;
}

double weight_at(ivec2 p) { return double(texelFetch(reference, p, 0).a); }

dvec3 load3(int i, bool of_colors) {
    dvec3 v = dvec3(0.0);
    for (int c = 0; c < CHANNELS; ++c) v[c] = of_colors ? colors[i * CHANNELS + c] : S[i * CHANNELS + c];
    return v;
}

void store_S(int i, dvec3 v) { for (int c = 0; c < CHANNELS; ++c) S[i * CHANNELS + c] = v[c]; }
void store_color(int i, dvec3 v) { for (int c = 0; c < CHANNELS; ++c) colors[i * CHANNELS + c] = v[c]; }

double energy_with(double w, dvec3 s, double q, dvec3 c) {
    return q - 2.0 * dot(c, s) + w * dot(c, c);
}

double energy_mean(double w, dvec3 s, double q) {
    return w > 0.0 ? q - dot(s, s) / w : 0.0;
}

// The energy of a cell with sums (w, s, q) under the run's colour rule; ``c`` is the
// colour the paper's rule uses (ignored by the mean rule).
double cell_energy(double w, dvec3 s, double q, dvec3 c) {
    return RULE_PAPER == 1 ? energy_with(w, s, q, c) : energy_mean(w, s, q);
}

// Squared error of pixel colour r against c, per unit weight.
double sq(dvec3 r, dvec3 c) { dvec3 d = r - c; return dot(d, d); }
