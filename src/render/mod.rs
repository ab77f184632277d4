//! The render world: extraction of traced objects; GPU buffers that change
//! only with their objects; the GPU hull update of objects whose deformation
//! changed; and systems in Bevy's `Core3d` schedule: after Bevy's prepass,
//! each object's screen rectangle and its trace (indirect compute dispatches,
//! nearest hit wins), and the hits into the view's prepasses where it has
//! them; after the opaque pass, one draw compositing the view's SDF pixels
//! into its colour and depth, lit by Bevy's PBR functions; and after Bevy's
//! shadow passes, the same traces from each shadow view, their depth drawn
//! into its shadow map.

mod extract;
mod hull_raster;
mod kept_bind_group;
mod object_stats;
mod pass;
mod pipelines;
mod prepare;
mod program_arena;
mod timing;
mod uploads;

use bevy::core_pipeline::core_3d::{main_opaque_pass_3d, main_transparent_pass_3d};
use bevy::core_pipeline::prepass::node::late_prepass;
use bevy::core_pipeline::schedule::{Core3d, Core3dSystems};
use bevy::pbr::{LATE_SHADOW_PASS, per_view_shadow_pass, shared_shadow_pass};
use bevy::prelude::*;
use bevy::render::render_resource::SpecializedRenderPipelines;
use bevy::render::{ExtractSchedule, Render, RenderApp, RenderStartup, RenderSystems};
use bevy::shader::Shader;

pub use object_stats::{NlstObjectStats, OBJECT_STATS_WORDS};
pub use pipelines::{composite_uniform_size, shadow_depth_uniform_size};

/// The shader handles, made from the composed sources at plugin build.
#[derive(Resource, Clone)]
pub(crate) struct NlstShaders {
    pub trace: Handle<Shader>,
    pub baseline_trace: Handle<Shader>,
    pub hull_update: Handle<Shader>,
    pub rects: Handle<Shader>,
    pub composite: Handle<Shader>,
    pub hull_raster: Handle<Shader>,
    pub raster_list: Handle<Shader>,
    pub shadow_depth: Handle<Shader>,
    pub deformation_motion: Handle<Shader>,
    pub object_stats: Handle<Shader>,
}

/// Adds the render-world half of [`crate::NlstPlugin`].
pub(crate) struct NlstRenderPlugin;

/// A WGSL shader asset that Bevy's pipeline cache makes with wgpu's runtime
/// checks (`ValidateShader::Enabled`: indices clamped into their buffers and
/// arrays, every loop bounded), which Bevy leaves out by default. These
/// shaders interpret data users give (SDF programs, deformer stacks, skin
/// volumes) and loop for as long as it asks, so a malformed encoding that
/// slipped past the CPU's checks reads nothing outside its buffers and never
/// hangs the GPU. The tests and `frame_budget` run and time the same code
/// (tests/support/device.rs `shader_module`).
pub(crate) fn checked_wgsl(source: String, path: impl Into<String>) -> Shader {
    Shader { validate_shader: bevy::shader::ValidateShader::Enabled, ..Shader::from_wgsl(source, path) }
}

impl Plugin for NlstRenderPlugin {
    fn build(&self, app: &mut App) {
        let Some(mut shaders) = app.world_mut().get_resource_mut::<Assets<Shader>>() else {
            warn!("bevy_nlst: no renderer (Assets<Shader> is missing); SDF objects are updated but not drawn");
            return;
        };
        let handles = NlstShaders {
            trace: shaders.add(checked_wgsl(crate::shaders::trace_shader_with_directives(), "bevy_nlst/trace.wgsl")),
            baseline_trace: shaders
                .add(checked_wgsl(crate::shaders::baseline_trace_shader(), "bevy_nlst/baseline_trace.wgsl")),
            hull_update: shaders
                .add(checked_wgsl(crate::shaders::hull_update_shader_with_directives(), "bevy_nlst/hull_update.wgsl")),
            rects: shaders.add(checked_wgsl(crate::shaders::rects_shader(), "bevy_nlst/rects.wgsl")),
            composite: shaders
                .add(checked_wgsl(crate::shaders::composite_shader_with_lighting(), "bevy_nlst/composite.wgsl")),
            raster_list: shaders.add(checked_wgsl(crate::shaders::raster_list_shader(), "bevy_nlst/raster_list.wgsl")),
            hull_raster: shaders
                .add(checked_wgsl(crate::shaders::hull_raster_shader_with_directives(), "bevy_nlst/hull_raster.wgsl")),
            shadow_depth: shaders
                .add(checked_wgsl(crate::shaders::shadow_depth_shader(), "bevy_nlst/shadow_depth.wgsl")),
            deformation_motion: shaders.add(checked_wgsl(
                crate::shaders::deformation_motion_shader_with_directives(),
                "bevy_nlst/deformation_motion.wgsl",
            )),
            object_stats: shaders
                .add(checked_wgsl(crate::shaders::object_stats_shader(), "bevy_nlst/object_stats.wgsl")),
        };
        let time = timing::RenderCpuTime::default();
        let object_stats = object_stats::ObjectStatsShared::default();
        app.insert_resource(time.clone())
            .insert_resource(object_stats.clone())
            .register_type::<NlstObjectStats>()
            .add_systems(PostUpdate, timing::read_render_cpu_time.after(crate::NlstSystems::UpdateHulls))
            .add_systems(PostUpdate, object_stats::read_object_stats.after(crate::NlstSystems::UpdateHulls));
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else { return };
        render_app
            .insert_resource(time)
            .insert_resource(object_stats)
            .init_resource::<object_stats::PendingObjectStats>()
            .insert_resource(handles)
            .init_resource::<extract::ExtractedSdfObjects>()
            .init_resource::<prepare::GpuObjectCache>()
            .init_resource::<prepare::ViewBufferCache>()
            .init_resource::<prepare::ShadowBufferCache>()
            .init_resource::<prepare::PreviousPlacements>()
            .init_resource::<prepare::ObjectBounds>()
            .init_resource::<SpecializedRenderPipelines<pipelines::NlstPipelines>>()
            .add_systems(RenderStartup, pipelines::init_pipelines.after(bevy::pbr::MeshPipelineSystems))
            .add_systems(RenderStartup, uploads::init_frame_uploads)
            .add_systems(ExtractSchedule, extract::extract_sdf_objects)
            .add_systems(
                Render,
                (
                    (prepare::prepare_objects, prepare::update_hulls_on_gpu)
                        .chain()
                        .in_set(RenderSystems::PrepareResources),
                    (prepare::prepare_shadow_views, prepare::prepare_views, uploads::finish_frame_uploads)
                        .chain()
                        .in_set(RenderSystems::PrepareBindGroups),
                    // After the frame's submission: its per-object figures mapped.
                    object_stats::map_object_stats.in_set(RenderSystems::Cleanup),
                    uploads::recall_frame_uploads.in_set(RenderSystems::Cleanup),
                ),
            )
            .add_systems(
                Core3d,
                (
                    // The traces after Bevy's prepass, their depth, normals
                    // and motion into its prepass textures (where the view has
                    // them) before SSAO and the rest read them; the colour
                    // after the opaque meshes.
                    (pass::nlst_trace_pass, pass::nlst_prepass)
                        .chain()
                        .after(late_prepass)
                        .in_set(Core3dSystems::Prepass),
                    pass::nlst_pass.after(main_opaque_pass_3d).before(main_transparent_pass_3d),
                    // Into the shadow maps after the meshes' shadow passes,
                    // before the main pass samples them.
                    pass::nlst_directional_shadow_pass
                        .after(per_view_shadow_pass::<LATE_SHADOW_PASS>)
                        .before(Core3dSystems::MainPass),
                    pass::nlst_shared_shadow_pass
                        .after(shared_shadow_pass::<LATE_SHADOW_PASS>)
                        .before(Core3dSystems::MainPass),
                ),
            );
    }
}
