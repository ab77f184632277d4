// How the composite's linear colour reaches the view's target. Bevy runs its
// tonemapping pass only for HDR views; in an LDR view StandardMaterial
// tonemaps and debands in its own fragment shader, so the composite does the
// same with Bevy's functions, the view's colour grading and tonemapping LUT
// (shader defs as Bevy's mesh pipeline sets them: TONEMAP_IN_SHADER, the
// TONEMAP_METHOD_*, DEBAND_DITHER). Plain WGSL (the naga tests) keeps the
// `#else` branches: the colour as it is.

#ifdef TONEMAP_IN_SHADER
#import bevy_core_pipeline::tonemapping::{tone_mapping, screen_space_dither}
#import bevy_render::{view::View, maths::powsafe}

@group(0) @binding(7) var<uniform> view: View;
#endif

fn to_display(color: vec3<f32>, frag_coord: vec2<f32>) -> vec3<f32> {
#ifdef TONEMAP_IN_SHADER
    var out = tone_mapping(vec4<f32>(color, 1.0), view.color_grading).rgb;
#ifdef DEBAND_DITHER
    // Dither in display space; the target's sRGB encoding follows.
    out = powsafe(powsafe(out, 1.0 / 2.2) + screen_space_dither(frag_coord), 2.2);
#endif
    return out;
#else
    return color;
#endif
}
