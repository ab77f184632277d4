// Per traced object of a view, what its pixels cost this frame (for
// inspectors: NlstSettings::object_stats, src/render/object_stats.rs): the
// pixels it holds (the nearest hit wins, so pixels another object took count
// for that one), those it hit, the SDF and Jacobian evaluations spent on
// them, and how many are fold-overs. Over the object's screen rectangle by
// the trace's indirect dispatch, after the traces.

// Per view entry: OBJECT_STATS_WORDS counters, cleared before this pass.
@group(0) @binding(0) var<storage, read_write> object_stats: array<atomic<u32>>;
// The view's trace bindings (trace.wgsl's group 1), those this pass reads.
@group(1) @binding(0) var<uniform> params: TraceParams;
@group(1) @binding(2) var<storage, read_write> out_info: array<vec4<u32>>;
@group(1) @binding(3) var<storage, read_write> out_owner: array<vec2<u32>>;
@group(1) @binding(4) var<storage, read> rects: array<vec4<u32>>;

const OBJECT_STATS_WORDS: u32 = 5u;

@compute @workgroup_size(8, 8, 1)
fn count_object_pixels(@builtin(global_invocation_id) id: vec3<u32>) {
    let rect = rects[params.slot];
    let pixel = id.xy + rect.xy;
    if (id.x >= rect.z || id.y >= rect.w || pixel.x >= params.size.x || pixel.y >= params.size.y) {
        return;
    }
    let i = pixel.y * params.size.x + pixel.x;
    let owner = out_owner[i];
    if (owner.x != params.stamp || owner.y != params.slot) {
        return;
    }
    let info = out_info[i];
    let outcome = info.x & 0xffu;
    let base = params.slot * OBJECT_STATS_WORDS;
    atomicAdd(&object_stats[base], 1u);
    atomicAdd(&object_stats[base + 1u], select(0u, 1u, outcome == OUTCOME_HIT));
    atomicAdd(&object_stats[base + 2u], info.z);
    atomicAdd(&object_stats[base + 3u], info.w);
    atomicAdd(&object_stats[base + 4u], select(0u, 1u, outcome == OUTCOME_FOLD_OVER));
}
