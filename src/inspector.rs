//! `NlstInspectorPlugin` (feature `inspector`): an egui panel (bevy_egui) of
//! the tracer's settings, the gizmos' toggles, the plugin's figures per frame,
//! and per SDF object its figures and its deformer layers and effectors, each
//! edited field by field through `Reflect`. A pointer over the panel does not
//! reach the scene (bevy_egui's picking hits stand in front of the objects').

use bevy::prelude::*;
use bevy::reflect::enums::{DynamicEnum, DynamicVariant, VariantInfo};
use bevy::reflect::structs::Struct;
use bevy::reflect::{PartialReflect, ReflectMut, ReflectRef, TypeInfo};
/// The egui version the inspector draws with, for [`inspector_ui`] in panels of your own.
pub use bevy_egui::egui;
use bevy_egui::{EguiContext, EguiPlugin, EguiPrimaryContextPass, PrimaryEguiContext};

use crate::NlstDiagnostics;
use crate::components::{ComputedSdfHull, SdfDeformer, SdfShape, ShapeDeformers};
use crate::effector::KelvinletEffector;
use crate::gizmos::NlstGizmos;
use crate::lattice_cage::LatticeCage;
use crate::render::NlstObjectStats;
use crate::settings::NlstSettings;
use crate::warp_effector::{BendEffector, TwistEffector};

/// Draws [`inspector_ui`] in a window on the primary egui context (adding
/// [`EguiPlugin`] and the gizmos if the app has none), while
/// [`NlstInspector::open`]; turns on [`NlstSettings::object_stats`].
#[derive(Default)]
pub struct NlstInspectorPlugin;

impl Plugin for NlstInspectorPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<EguiPlugin>() {
            app.add_plugins(EguiPlugin::default());
        }
        if !app.is_plugin_added::<crate::gizmos::NlstGizmosPlugin>() {
            app.add_plugins(crate::gizmos::NlstGizmosPlugin);
        }
        // Each object's GPU figures, for the panel (off again in the settings).
        app.world_mut().get_resource_or_init::<NlstSettings>().object_stats = true;
        app.init_resource::<NlstInspector>()
            .register_type::<NlstInspector>()
            .add_systems(EguiPrimaryContextPass, inspector_window.run_if(|i: Res<NlstInspector>| i.open));
    }
}

/// The inspector window's state.
#[derive(Resource, Reflect, Clone, Debug, PartialEq)]
#[reflect(Resource, Default)]
pub struct NlstInspector {
    /// Whether the window is shown.
    pub open: bool,
}

impl Default for NlstInspector {
    fn default() -> Self {
        NlstInspector { open: true }
    }
}

fn inspector_window(world: &mut World) {
    let Ok(mut context) = world.query_filtered::<&mut EguiContext, With<PrimaryEguiContext>>().single_mut(world) else {
        return;
    };
    // egui's context is shared: a clone lets the panel borrow the world.
    let ctx = context.get_mut().clone();
    egui::Window::new("bevy_nlst").default_width(340.0).default_pos((8.0, 8.0)).show(&ctx, |ui| {
        egui::ScrollArea::vertical().max_height(600.0).show(ui, |ui| inspector_ui(ui, world));
    });
}

/// The inspector's contents, for embedding in a panel of your own: settings,
/// gizmos, figures, objects. Edits are written back only when a value changed,
/// so change detection sees only real edits.
pub fn inspector_ui(ui: &mut egui::Ui, world: &mut World) {
    egui::CollapsingHeader::new("Settings").default_open(true).show(ui, |ui| {
        edit_resource::<NlstSettings>(ui, world);
    });
    egui::CollapsingHeader::new("Gizmos").default_open(true).show(ui, |ui| {
        edit_resource::<NlstGizmos>(ui, world);
        edit_resource::<NlstInspector>(ui, world);
    });
    // Where `RenderDiagnosticsPlugin` measures it (timestamp queries).
    let gpu_ms = world
        .get_resource::<bevy::diagnostic::DiagnosticsStore>()
        .and_then(|store| store.get(&bevy::diagnostic::DiagnosticPath::new("render/nlst/elapsed_gpu")))
        .and_then(|d| d.smoothed());
    egui::CollapsingHeader::new("Frame").default_open(true).show(ui, |ui| {
        if let Some(d) = world.get_resource::<NlstDiagnostics>() {
            egui::Grid::new("nlst_frame").show(ui, |ui| {
                row(ui, "hull update", format!("{:.2} ms", d.hull_update_ms));
                row(ui, "skin update", format!("{:.2} ms", d.skin_update_ms));
                row(ui, "effector update", format!("{:.2} ms", d.effector_update_ms));
                row(ui, "render CPU", format!("{:.2} ms", d.render_cpu_ms));
                row(ui, "hulls rebuilt / re-posed", format!("{} / {}", d.hulls_rebuilt, d.stacks_updated));
                row(ui, "traces (rasterised starts)", format!("{} ({})", d.traces, d.rasterised_traces));
                row(ui, "shadow traces", d.shadow_traces.to_string());
                if let Some(gpu) = gpu_ms {
                    row(ui, "GPU (all SDF traces)", format!("{gpu:.2} ms"));
                }
                row(
                    ui,
                    "GPU memory",
                    format!("{:.1} MiB in {} buffers", d.gpu_bytes as f64 / 1048576.0, d.gpu_buffers),
                );
                row(ui, "uploaded", format!("{:.1} KiB a frame", d.uploaded_bytes as f64 / 1024.0));
                row(ui, "view bind groups made", d.bind_groups_made.to_string());
                row(ui, "pipelines compiling", d.pipelines_compiling.to_string());
            });
        }
    });
    egui::CollapsingHeader::new("Objects").default_open(true).show(ui, |ui| objects_ui(ui, world));
}

fn row(ui: &mut egui::Ui, name: &str, value: String) {
    ui.label(name);
    ui.label(value);
    ui.end_row();
}

fn objects_ui(ui: &mut egui::Ui, world: &mut World) {
    let mut objects: Vec<(Entity, String)> = world
        .query_filtered::<(Entity, Option<&Name>), With<SdfShape>>()
        .iter(world)
        .map(|(e, name)| (e, name.map_or_else(|| format!("SDF object {e}"), |n| format!("{n} ({e})"))))
        .collect();
    objects.sort_by_key(|(e, _)| *e);
    for (entity, title) in objects {
        egui::CollapsingHeader::new(title).id_salt(entity).show(ui, |ui| {
            let entity_ref = world.entity(entity);
            if let Some(hull) = entity_ref.get::<ComputedSdfHull>() {
                egui::Grid::new(("figures", entity)).show(ui, |ui| {
                    row(ui, "hull triangles", hull.triangle_count().to_string());
                    row(ui, "hull built / posed", format!("{} / {} times", hull.generation(), hull.stack_generation()));
                    row(ui, "last hull update", format!("{:.3} ms", hull.update_ms()));
                    if let Some(e) = hull.error() {
                        row(ui, "error", e.to_string());
                    }
                    row(ui, "deformer layers", entity_ref.get::<ShapeDeformers>().map_or(0, |d| d.len()).to_string());
                    if let Some(s) = entity_ref.get::<NlstObjectStats>() {
                        let per_pixel = |n: u64| if s.pixels > 0 { n as f64 / s.pixels as f64 } else { 0.0 };
                        row(ui, "pixels (hit)", format!("{} ({})", s.pixels, s.hit_pixels));
                        row(ui, "SDF evaluations / pixel", format!("{:.1}", per_pixel(s.sdf_evaluations)));
                        row(ui, "Jacobian evaluations / pixel", format!("{:.1}", per_pixel(s.jacobian_evaluations)));
                        row(ui, "fold-over pixels", s.fold_over_pixels.to_string());
                        row(ui, "GPU (traces)", format!("{:.3} ms", s.gpu_ms));
                    }
                });
            }
            let layers: Vec<Entity> =
                world.get::<ShapeDeformers>(entity).map(|d| d.entities().to_vec()).unwrap_or_default();
            for layer in layers {
                ui.separator();
                ui.push_id(layer, |ui| layer_ui(ui, world, layer));
            }
        });
    }
}

/// An effector's own parameters where the layer has one (the effector writes
/// the layer every frame), else the layer's deformer itself.
fn layer_ui(ui: &mut egui::Ui, world: &mut World, layer: Entity) {
    let name = world.get::<Name>(layer).map_or_else(|| format!("{layer}"), |n| n.to_string());
    let edited = edit_component::<KelvinletEffector>(ui, world, layer, &format!("Kelvinlet effector {name}"))
        || edit_component::<TwistEffector>(ui, world, layer, &format!("twist effector {name}"))
        || edit_component::<BendEffector>(ui, world, layer, &format!("bend effector {name}"))
        || edit_component::<LatticeCage>(ui, world, layer, &format!("lattice cage {name}"));
    if !edited {
        edit_component::<SdfDeformer>(ui, world, layer, &format!("layer {name}"));
    }
}

/// Edits a copy of the resource and writes it back when it changed.
fn edit_resource<R: Resource + Reflect + Clone + PartialEq>(ui: &mut egui::Ui, world: &mut World) {
    let Some(before) = world.get_resource::<R>().cloned() else { return };
    let mut value = before.clone();
    ui.push_id(std::any::type_name::<R>(), |ui| edit_fields(ui, value.as_partial_reflect_mut()));
    if value != before {
        world.insert_resource(value);
    }
}

/// Edits the entity's `C` under `title` if it has one: whether it has.
fn edit_component<C: Component<Mutability = bevy::ecs::component::Mutable> + Reflect + Clone>(
    ui: &mut egui::Ui,
    world: &mut World,
    entity: Entity,
    title: &str,
) -> bool {
    let Some(mut value) = world.get::<C>(entity).cloned() else { return false };
    ui.label(egui::RichText::new(title).strong());
    if edit_fields(ui, value.as_partial_reflect_mut())
        && let Some(mut stored) = world.get_mut::<C>(entity)
    {
        *stored = value;
    }
    true
}

/// A struct's, tuple's or enum variant's fields, one row each; any other
/// value as itself. Whether something changed.
pub fn edit_fields(ui: &mut egui::Ui, value: &mut dyn PartialReflect) -> bool {
    let mut changed = false;
    match value.reflect_mut() {
        ReflectMut::Struct(s) => {
            for i in 0..s.field_len() {
                let name = s.name_at(i).unwrap_or("?").replace('_', " ");
                if let Some(field) = s.field_at_mut(i) {
                    ui.push_id(i, |ui| changed |= edit_named(ui, &name, field));
                }
            }
        }
        ReflectMut::Enum(e) if e.field_len() > 0 => {
            ui.label(e.variant_name().to_string());
            for i in 0..e.field_len() {
                let name = e.name_at(i).map_or_else(|| i.to_string(), |n| n.replace('_', " "));
                if let Some(field) = e.field_at_mut(i) {
                    ui.push_id(i, |ui| changed |= edit_named(ui, &name, field));
                }
            }
        }
        _ => changed |= edit_value(ui, value),
    }
    changed
}

/// One field: a check box for a flag, else its name and its editor.
fn edit_named(ui: &mut egui::Ui, name: &str, value: &mut dyn PartialReflect) -> bool {
    if let Some(flag) = value.try_downcast_mut::<bool>() {
        return ui.checkbox(flag, name).changed();
    }
    if is_inline(value) {
        return ui
            .horizontal(|ui| {
                ui.label(name);
                edit_value(ui, value)
            })
            .inner;
    }
    let mut changed = false;
    egui::CollapsingHeader::new(name).default_open(true).show(ui, |ui| changed = edit_fields(ui, value));
    changed
}

/// Numbers, small vectors and enums without fields fit on one row.
fn is_inline(value: &dyn PartialReflect) -> bool {
    if is_number(value) {
        return true;
    }
    match value.reflect_ref() {
        ReflectRef::Struct(s) => is_vector(s),
        ReflectRef::Enum(e) => e.field_len() == 0,
        ReflectRef::Opaque(_) => true,
        _ => false,
    }
}

fn is_number(value: &dyn PartialReflect) -> bool {
    value.try_as_reflect().map(|v| v.as_any()).is_some_and(|any| {
        any.is::<f32>() || any.is::<f64>() || any.is::<u32>() || any.is::<i32>() || any.is::<usize>()
    })
}

/// A value on one row where it fits (a number, a vector's components, an
/// enum's variant chooser), else its fields.
fn edit_value(ui: &mut egui::Ui, value: &mut dyn PartialReflect) -> bool {
    macro_rules! number {
        ($($t:ty => $speed:expr),*) => {$(
            if let Some(v) = value.try_downcast_mut::<$t>() {
                return ui.add(egui::DragValue::new(v).speed($speed)).changed();
            }
        )*};
    }
    number!(f32 => 0.005, f64 => 0.005, u32 => 0.1, i32 => 0.1, usize => 0.1);
    if let Some(flag) = value.try_downcast_mut::<bool>() {
        return ui.checkbox(flag, "").changed();
    }
    let unit_variants = unit_variants(value);
    match value.reflect_mut() {
        ReflectMut::Struct(s) if is_vector(s) => {
            let mut changed = false;
            for i in 0..s.field_len() {
                if let Some(field) = s.field_at_mut(i) {
                    changed |= edit_value(ui, field);
                }
            }
            changed
        }
        ReflectMut::Enum(e) if e.field_len() == 0 && !unit_variants.is_empty() => {
            let mut chosen = e.variant_name().to_string();
            egui::ComboBox::from_id_salt("variant").selected_text(&chosen).show_ui(ui, |ui| {
                for name in &unit_variants {
                    ui.selectable_value(&mut chosen, name.clone(), name);
                }
            });
            if chosen != e.variant_name() {
                e.apply(&DynamicEnum::new(chosen, DynamicVariant::Unit));
                return true;
            }
            false
        }
        ReflectMut::List(list) => {
            let mut changed = false;
            ui.label(format!("{} items", list.len()));
            egui::CollapsingHeader::new("items").default_open(false).show(ui, |ui| {
                for i in 0..list.len().min(64) {
                    if let Some(item) = list.get_mut(i) {
                        ui.push_id(i, |ui| changed |= edit_named(ui, &i.to_string(), item));
                    }
                }
            });
            changed
        }
        ReflectMut::Opaque(_) => {
            ui.label(value.reflect_short_type_path().to_string());
            false
        }
        _ => edit_fields(ui, value),
    }
}

/// At most four fields, all numbers: a vector, a quaternion, a colour.
fn is_vector(s: &dyn Struct) -> bool {
    s.field_len() <= 4 && (0..s.field_len()).all(|i| s.field_at(i).is_some_and(is_number))
}

/// The variants of an enum whose variants all have no fields, else none.
fn unit_variants(value: &dyn PartialReflect) -> Vec<String> {
    let Some(TypeInfo::Enum(info)) = value.get_represented_type_info() else { return Vec::new() };
    if !info.iter().all(|v| matches!(v, VariantInfo::Unit(_))) {
        return Vec::new();
    }
    info.iter().map(|v| v.name().to_string()).collect()
}
