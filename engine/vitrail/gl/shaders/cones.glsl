#version 450 core
// Discrete Voronoi image by cones (section 3.1, after Hoff et al.): one instanced draw,
// one quad per site.  Each fragment computes its exact squared distance to the site in
// integers and writes it as depth, so the depth test keeps the nearest site.  Equal
// depths keep the earlier primitive (GL applies per-fragment tests in primitive order,
// and instances are drawn in index order), which is the tie rule: lowest index wins.
//
// Variant SECOND_NEAREST: the fragments of the site that owns the pixel (read from the
// labels texture) are discarded, which leaves the nearest *other* site: the paper's
// "Voronoi image of all sites except S" (4.3) for every S at once.
//
// Attachments hold id = index + 1, so a cleared 0 means "no site reaches this pixel".

#ifdef VERTEX_SHADER
layout(location = 0) in vec2 corner;   // per vertex: (-1, -1) .. (1, 1)
layout(location = 1) in ivec2 site;    // per instance: pixel of the site
uniform vec2 size;                     // image width, height in pixels
uniform float half_size;               // half the quad side, in pixels
flat out ivec2 v_site;
flat out int v_id;

void main() {
    vec2 p = vec2(site) + 0.5 + corner * (half_size + 0.5);
    gl_Position = vec4(p / size * 2.0 - 1.0, 0.0, 1.0);
    v_site = site;
    v_id = gl_InstanceID + 1;
}
#endif

#ifdef FRAGMENT_SHADER
flat in ivec2 v_site;
flat in int v_id;
layout(location = 0) out int id;
#ifdef SECOND_NEAREST
uniform isampler2D labels;
#endif
// Depth is d^2 / 2^20: steps of 2^-20 survive any depth format of 24 bits or more
// exactly; farther fragments are dropped (the caller checks that none was needed).
const int MAX_D2 = (1 << 20) - 1;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 d = p - v_site;
    int d2 = d.x * d.x + d.y * d.y;
    if (d2 >= MAX_D2) discard;
#ifdef SECOND_NEAREST
    if (texelFetch(labels, p, 0).r == v_id) discard;
#endif
    gl_FragDepth = float(d2) * (1.0 / 1048576.0);
    id = v_id;
}
#endif
