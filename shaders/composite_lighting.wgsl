// Composite, the lighting: each traced hit lit by Bevy's own PBR functions
// with the view's bindings (its lights, clusters, shadow maps, environment
// maps, SSAO, fog, and in LDR views its tonemapping), as a StandardMaterial
// mesh with the same fields is lit, then written with its depth, tested
// against the meshes' (reverse Z). Shader defs as Bevy's mesh pipeline sets
// them for the view (render/pipelines.rs `pbr_view_shader_defs`).

#import bevy_pbr::{
    pbr_functions,
    pbr_types,
    mesh_types::MESH_FLAGS_SHADOW_RECEIVER_BIT,
}
#ifdef SCREEN_SPACE_AMBIENT_OCCLUSION
#import bevy_pbr::{
    lighting::perceptualRoughnessToRoughness,
    mesh_view_bindings::screen_space_ambient_occlusion_texture,
    ssao_utils::ssao_multibounce,
}
#endif

struct FragmentOut {
    @location(0) color: vec4<f32>,
    @builtin(frag_depth) depth: f32,
    // At silhouettes under MSAA, the samples the object covers.
    @builtin(sample_mask) mask: u32,
}

// The PBR input of a traced hit: its material as StandardMaterial's fields
// (fog on, as StandardMaterial's default), where it lies, its normal.
fn pbr_input_of(pixel: CompositePixel, frag_xy: vec2<f32>) -> pbr_types::PbrInput {
    var input = pbr_types::pbr_input_new();
    let m = pixel.material;
    input.material.base_color = m.base_color;
    input.material.emissive = m.emissive;
    input.material.perceptual_roughness = m.params.x;
    input.material.metallic = m.params.y;
    input.material.flags |= pbr_types::STANDARD_MATERIAL_FLAGS_FOG_ENABLED_BIT;
    if (m.params.z > 0.5) {
        input.material.flags |= pbr_types::STANDARD_MATERIAL_FLAGS_UNLIT_BIT;
    }
    if (m.params.w > 0.5) {
        input.flags |= MESH_FLAGS_SHADOW_RECEIVER_BIT;
    }
    input.frag_coord = vec4<f32>(frag_xy, pixel.depth, 1.0);
    input.world_position = vec4<f32>(pixel.position, 1.0);
    input.world_normal = pixel.normal;
    input.N = pixel.normal;
    input.is_orthographic = u.orthographic != 0u;
    input.V = pbr_functions::calculate_view(input.world_position, input.is_orthographic);
#ifdef SCREEN_SPACE_AMBIENT_OCCLUSION
    // As StandardMaterial takes it: diffuse occlusion with multiple bounces,
    // specular occlusion estimated from it (Lagarde and de Rousiers 2014).
    let ssao = textureLoad(screen_space_ambient_occlusion_texture, vec2<i32>(frag_xy), 0i).r;
    input.diffuse_occlusion = min(input.diffuse_occlusion, ssao_multibounce(ssao, m.base_color.rgb));
    let n_dot_v = max(dot(input.N, input.V), 0.0001);
    let roughness = perceptualRoughnessToRoughness(m.params.x);
    input.specular_occlusion = saturate(pow(n_dot_v + ssao, exp2(-16.0 * roughness - 1.0)) - 1.0 + ssao);
#endif
    return input;
}

@fragment
fn composite_fragment(@builtin(position) position: vec4<f32>) -> FragmentOut {
    let pixel = composite_pixel(position.xy);
    if (pixel.shows == SHOWS_NOTHING || pixel.mask == 0u) {
        discard;
    }
    var input = pbr_input_of(pixel, position.xy);
    var color = input.material.base_color;
    if (pixel.shows == SHOWS_SURFACE && (input.material.flags & pbr_types::STANDARD_MATERIAL_FLAGS_UNLIT_BIT) == 0u) {
        color = pbr_functions::apply_pbr_lighting(input);
    }
    if (pixel.debug_mix > 0.0) {
        color = vec4<f32>(mix(color.rgb, pixel.debug_color, pixel.debug_mix), 1.0);
        // Debug colours as they are: no fog (tonemapped in LDR views still).
        input.material.flags &= ~pbr_types::STANDARD_MATERIAL_FLAGS_FOG_ENABLED_BIT;
    }
    var out: FragmentOut;
    out.color = vec4<f32>(pbr_functions::main_pass_post_lighting_processing(input, color).rgb, 1.0);
    out.depth = pixel.depth;
    out.mask = pixel.mask;
    return out;
}
