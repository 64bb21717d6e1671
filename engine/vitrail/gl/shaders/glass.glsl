#version 450 core
// The mosaic's effects (section 5.2), drawn per sample into a multisampled target:
// each cell polygon is a triangle fan (one instance a cell); its glass is Gouraud-shaded
// along scanlines from its corner colours, as the CPU renderer does (vitrail._render:
// interpolated down the left and right edges at the sample's row, then across); lead of
// half-width h_t lies where the sample is within h_t of edge t (the band of equation 2,
// each cell drawing the half on its side).  Resolving the samples anti-aliases the lead
// and the cell edges.  Coordinates are output pixels, y down the rows.

layout(std430, binding = 0) readonly buffer Vertices { vec2 vertices[]; };  // N * cap
layout(std430, binding = 1) readonly buffer Corners { vec4 corners[]; };    // N * cap
layout(std430, binding = 2) readonly buffer Edges { vec4 edges[]; };        // N * cap
layout(std430, binding = 3) readonly buffer Cells { vec2 cells[]; };        // count, alpha
uniform int cap;

#ifdef VERTEX_SHADER
uniform vec2 out_size;
flat out int v_cell;

void main() {
    int cell = gl_InstanceID;
    int k = gl_VertexID % 3;
    int index = k == 0 ? 0 : gl_VertexID / 3 + k;  // triangle t of the fan: 0, t + 1, t + 2
    vec2 p = vertices[cell * cap + index];
    gl_Position = vec4(p / out_size * 2.0 - 1.0, 0.0, 1.0);
    v_cell = cell;
}
#endif

#ifdef FRAGMENT_SHADER
flat in int v_cell;
uniform vec4 lead;
layout(location = 0) out vec4 color;

void main() {
    // Reading gl_SamplePosition runs this once per sample, at the sample.
    vec2 p = floor(gl_FragCoord.xy) + gl_SamplePosition;
    int base = v_cell * cap;
    int count = int(cells[v_cell].x);
    float xl = 0.0, xr = 0.0;
    vec4 cl = corners[base], cr = corners[base];
    for (int t = 0; t < count; ++t) {
        int u = t + 1 < count ? t + 1 : 0;
        vec2 a = vertices[base + t], b = vertices[base + u];
        if (p.y < min(a.y, b.y) || p.y >= max(a.y, b.y)) continue;
        float f = (p.y - a.y) / (b.y - a.y);
        float x = clamp(a.x + (b.x - a.x) * f, min(a.x, b.x), max(a.x, b.x));
        vec4 c = mix(corners[base + t], corners[base + u], f);
        if (b.y > a.y) { xr = x; cr = c; } else { xl = x; cl = c; }
    }
    vec4 glass = xr - xl > 0.0 ? cl + (cr - cl) * ((p.x - xl) / (xr - xl)) : cl;
    glass = clamp(glass, 0.0, 1.0);
    bool in_lead = false;
    for (int t = 0; t < count; ++t) {
        vec4 e = edges[base + t];  // inward normal, offset, half-width
        if (e.w > 0.0 && dot(e.xy, p) - e.z < e.w) in_lead = true;
    }
    color = vec4(in_lead ? lead.rgb : glass.rgb, cells[v_cell].y);
}
#endif
