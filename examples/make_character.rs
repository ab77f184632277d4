//! Generates the small rigged character `assets/character/worm.gltf` from its
//! SDF body `assets/character/worm.sdf.ron`: the body meshed by surface nets,
//! skinned to a chain of four joints with the automatic bone weights, and a
//! two-second looping animation ("sway") that bends it. The output is part of
//! the repository (CC0, like everything generated here); run this again after
//! changing the body or the rig.
//!
//! ```sh
//! cargo run --example make_character
//! ```

use base64::Engine;
use bevy_nlst::nlst::baseline::DeformedMesh;
use bevy_nlst::nlst::deform::{DeformStack, LinearBlendSkin, SkinJoint};
use bevy_nlst::nlst::glam::{DAffine3, DQuat, DVec3};
use bevy_nlst::nlst::sdf::{SdfNode, SdfProgram};
use serde_json::{Value, json};

/// Joint heads in the bind pose (each joint's tail is the next one's head).
pub const JOINTS: [[f64; 3]; 4] = [[0.0, 0.0, 0.0], [0.0, 0.8, 0.0], [0.0, 1.6, 0.0], [0.0, 2.35, 0.0]];
/// The last joint's tail (the top of the head).
const TOP: [f64; 3] = [0.0, 2.95, 0.0];
/// Falloff radius of the automatic weights baked into the vertices.
const SUPPORT: f64 = 0.45;
/// Animation length in seconds, and keys per second.
const DURATION: f64 = 2.0;
const KEYS_PER_SECOND: f64 = 10.0;

/// The sway: joint `j`'s rotation about Z (and a little X) at time `t`.
fn pose(j: usize, t: f64) -> DQuat {
    let phase = std::f64::consts::TAU * t / DURATION;
    let amplitude = [0.0, 0.5, 0.6, 0.35][j];
    DQuat::from_rotation_z(amplitude * phase.sin()) * DQuat::from_rotation_x(0.15 * amplitude * (2.0 * phase).sin())
}

/// Little-endian bytes of f32s, u16s or u32s, padded to 4 bytes.
struct Buffer {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Buffer {
    fn push(&mut self, data: &[u8], count: usize, component: u32, kind: &str, extra: Value) -> usize {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        self.views.push(json!({ "buffer": 0, "byteOffset": self.bytes.len(), "byteLength": data.len() }));
        self.bytes.extend_from_slice(data);
        let mut accessor =
            json!({ "bufferView": self.views.len() - 1, "componentType": component, "count": count, "type": kind });
        if let (Some(a), Some(e)) = (accessor.as_object_mut(), extra.as_object()) {
            a.extend(e.clone());
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    fn floats(&mut self, v: &[f32], count: usize, kind: &str, extra: Value) -> usize {
        let data: Vec<u8> = v.iter().flat_map(|f| f.to_le_bytes()).collect();
        self.push(&data, count, 5126, kind, extra)
    }
}

fn main() {
    let dir = format!("{}/assets/character", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(format!("{dir}/worm.sdf.ron")).expect("worm.sdf.ron");
    let body = SdfNode::from_ron(&text, "worm.sdf.ron").expect("a valid SDF");
    let sdf = SdfProgram::compile(&body).expect("compiles");
    let mesh = DeformedMesh::build(&sdf, &DeformStack::default(), 40).expect("meshes");

    let heads: Vec<DVec3> = JOINTS.iter().map(|&p| DVec3::from_array(p)).collect();
    let tails: Vec<DVec3> = heads.iter().skip(1).copied().chain([DVec3::from_array(TOP)]).collect();
    let skin = LinearBlendSkin::from_bones(
        heads.iter().zip(&tails).map(|(&head, &tail)| SkinJoint { head, tail, matrix: DAffine3::IDENTITY }).collect(),
        SUPPORT,
    );

    let mut buf = Buffer { bytes: Vec::new(), views: Vec::new(), accessors: Vec::new() };
    let positions: Vec<f32> = mesh.positions.iter().flat_map(|p| p.as_vec3().to_array()).collect();
    let (lo, hi) =
        mesh.positions.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(l, h), p| (l.min(*p), h.max(*p)));
    let position = buf.floats(
        &positions,
        mesh.positions.len(),
        "VEC3",
        json!({ "min": lo.as_vec3().to_array(), "max": hi.as_vec3().to_array() }),
    );
    let normals: Vec<f32> = mesh.normals.iter().flat_map(|n| n.as_vec3().to_array()).collect();
    let normal = buf.floats(&normals, mesh.normals.len(), "VEC3", json!({}));
    // The four strongest bone weights per vertex.
    let (mut joints, mut weights) = (Vec::new(), Vec::new());
    for p in &mesh.positions {
        let mut w = skin.bone_weights(*p);
        w.sort_by(|a, b| b.1.total_cmp(&a.1));
        w.truncate(4);
        let sum: f64 = w.iter().map(|e| e.1).sum();
        for k in 0..4 {
            let (j, v) = w.get(k).map_or((0, 0.0), |e| (e.0 as u16, (e.1 / sum) as f32));
            joints.extend(j.to_le_bytes());
            weights.push(v);
        }
    }
    let joint = buf.push(&joints, mesh.positions.len(), 5123, "VEC4", json!({}));
    let weight = buf.floats(&weights, mesh.positions.len(), "VEC4", json!({}));
    // Counter-clockwise seen from outside, as glTF's front faces are.
    let indices: Vec<u8> = mesh
        .triangles
        .iter()
        .flat_map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            let outward = (b - a).cross(c - a).dot(mesh.normals[t[0] as usize]) >= 0.0;
            let t = if outward { *t } else { [t[0], t[2], t[1]] };
            t.into_iter().flat_map(u32::to_le_bytes)
        })
        .collect();
    let index = buf.push(&indices, mesh.triangles.len() * 3, 5125, "SCALAR", json!({}));
    let ibms: Vec<f32> =
        heads.iter().flat_map(|h| bevy::math::Mat4::from_translation(-h.as_vec3()).to_cols_array()).collect();
    let ibm = buf.floats(&ibms, heads.len(), "MAT4", json!({}));

    let keys = (DURATION * KEYS_PER_SECOND) as usize + 1;
    let times: Vec<f32> = (0..keys).map(|k| (k as f64 / KEYS_PER_SECOND) as f32).collect();
    let time = buf.floats(&times, keys, "SCALAR", json!({ "min": [0.0], "max": [DURATION as f32] }));
    let (mut samplers, mut channels) = (Vec::new(), Vec::new());
    for j in 1..heads.len() {
        let rotations: Vec<f32> = times.iter().flat_map(|&t| pose(j, t as f64).as_quat().to_array()).collect();
        let output = buf.floats(&rotations, keys, "VEC4", json!({}));
        samplers.push(json!({ "input": time, "output": output, "interpolation": "LINEAR" }));
        channels.push(json!({ "sampler": samplers.len() - 1, "target": { "node": 1 + j, "path": "rotation" } }));
    }

    let child_translation = |j: usize| (heads[j] - heads[j - 1]).as_vec3().to_array();
    let gltf = json!({
        "asset": { "version": "2.0", "generator": "bevy_nlst examples/make_character.rs" },
        "scene": 0,
        "scenes": [{ "name": "Worm", "nodes": [0] }],
        "nodes": [
            { "name": "Worm", "children": [1, 5] },
            { "name": "Root", "translation": heads[0].as_vec3().to_array(), "children": [2] },
            { "name": "Lower", "translation": child_translation(1), "children": [3] },
            { "name": "Upper", "translation": child_translation(2), "children": [4] },
            { "name": "Head", "translation": child_translation(3) },
            { "name": "Body", "mesh": 0, "skin": 0 },
        ],
        "meshes": [{ "name": "Body", "primitives": [{
            "attributes": { "POSITION": position, "NORMAL": normal, "JOINTS_0": joint, "WEIGHTS_0": weight },
            "indices": index,
            "material": 0,
        }]}],
        "materials": [{ "name": "Skin", "pbrMetallicRoughness": {
            "baseColorFactor": [0.85, 0.45, 0.35, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.6 } }],
        "skins": [{ "name": "Rig", "joints": [1, 2, 3, 4], "inverseBindMatrices": ibm, "skeleton": 1 }],
        "animations": [{ "name": "sway", "samplers": samplers, "channels": channels }],
        "buffers": [{
            "byteLength": buf.bytes.len(),
            "uri": format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&buf.bytes)),
        }],
        "bufferViews": buf.views,
        "accessors": buf.accessors,
    });
    let path = format!("{dir}/worm.gltf");
    std::fs::write(&path, serde_json::to_string(&gltf).expect("json")).expect("write worm.gltf");
    println!(
        "wrote {path}: {} vertices, {} triangles, {} joints, {keys} keys",
        mesh.positions.len(),
        mesh.triangles.len(),
        heads.len()
    );
}
