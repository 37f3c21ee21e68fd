//! The model's own skeleton as a glTF asset, and model poses as its node tracks.
//!
//! Node 0 is `root`, the character root (on the ground under the hips, facing +Z; the root
//! motion); node `1 + j` is model joint `j` under its parent (the hips under `root`), at its
//! rest offset in metres with the identity rotation, so a pose's local rotations are the
//! nodes' rotations as they are. One skin holds them all, `root` first (an engine finds the
//! root motion on a bone). With a mesh, each bone gets a tapered box rigidly bound to it.

use std::collections::BTreeMap;

use glam::{Quat, Vec3};
use gltf_json as json;
use json::accessor::{ComponentType, Type};
use json::validation::Checked::Valid;
use rsmt::skeleton::Skeleton;

use super::anim::Tracks;
use super::asset::Asset;

/// The `root` node's name.
pub const ROOT_NAME: &str = "root";

fn node(name: &str, translation: Vec3, children: Vec<usize>) -> json::Node {
    json::Node {
        camera: None,
        children: (!children.is_empty()).then(|| {
            children
                .iter()
                .map(|&c| json::Index::new(c as u32))
                .collect()
        }),
        extensions: None,
        extras: Default::default(),
        matrix: None,
        mesh: None,
        name: Some(name.to_string()),
        rotation: None,
        scale: None,
        translation: (translation != Vec3::ZERO).then(|| translation.to_array()),
        skin: None,
        weights: None,
    }
}

/// Rest world positions of the joints, metres.
fn rest_positions(skel: &Skeleton) -> Vec<Vec3> {
    let mut p = vec![Vec3::ZERO; skel.num_joints()];
    for j in 0..skel.num_joints() {
        let off = skel.offsets[j] / skel.model_per_metre;
        p[j] = skel.parent(j).map_or(off, |q| p[q] + off);
    }
    p
}

/// The model's skeleton as an asset ([module docs](self)), with a generated body when `mesh`.
pub fn skeleton_asset(skel: &Skeleton, mesh: bool, generator: &str) -> Asset {
    let j = skel.num_joints();
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some(generator.to_string()),
            ..Default::default()
        },
        ..Default::default()
    };
    root.push(node(ROOT_NAME, Vec3::ZERO, vec![1]));
    for k in 0..j {
        let children = skel.children[k].iter().map(|&c| c + 1).collect();
        let off = skel.offsets[k] / skel.model_per_metre;
        root.push(node(&skel.names[k], off, children));
    }
    let mut asset = Asset::new(root);
    // Inverse bind matrices: the rest pose has identity rotations, so each is a translation.
    let rest = rest_positions(skel);
    let mut ibm = Vec::with_capacity(16 * (j + 1));
    for p in std::iter::once(Vec3::ZERO).chain(rest.iter().copied()) {
        let m = glam::Mat4::from_translation(-p);
        ibm.extend_from_slice(&m.to_cols_array());
    }
    let mut data: Vec<u8> = ibm.iter().flat_map(|x| x.to_le_bytes()).collect();
    let body = mesh.then(|| body(skel, &rest));
    if let Some(b) = &body {
        for part in [&b.positions, &b.weights] {
            data.extend(part.iter().flat_map(|x| x.to_le_bytes()));
        }
        for part in [&b.joints, &b.indices] {
            data.extend(part.iter().flat_map(|x| x.to_le_bytes()));
        }
    }
    let buffer = asset.push_buffer(data);
    let ibm = asset.push_accessor(buffer, 0, j + 1, ComponentType::F32, Type::Mat4);
    let skin = asset.root.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm),
        joints: (0..=j as u32).map(json::Index::new).collect(),
        name: Some("rsmt".into()),
        skeleton: Some(json::Index::new(0)),
    });
    let mut scene_nodes = vec![json::Index::new(0)];
    if let Some(b) = body {
        let mut at = 64 * (j + 1);
        let pos = asset.push_f32_accessor(buffer, at, &b.positions, Type::Vec3);
        at += 4 * b.positions.len();
        let wts = asset.push_f32_accessor(buffer, at, &b.weights, Type::Vec4);
        at += 4 * b.weights.len();
        let jts = asset.push_accessor(
            buffer,
            at,
            b.joints.len() / 4,
            ComponentType::U16,
            Type::Vec4,
        );
        at += 2 * b.joints.len();
        let idx = asset.push_accessor(
            buffer,
            at,
            b.indices.len(),
            ComponentType::U16,
            Type::Scalar,
        );
        let attributes = BTreeMap::from([
            (Valid(json::mesh::Semantic::Positions), pos),
            (Valid(json::mesh::Semantic::Weights(0)), wts),
            (Valid(json::mesh::Semantic::Joints(0)), jts),
        ]);
        let mesh = asset.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some("body".into()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: Default::default(),
                indices: Some(idx),
                material: None,
                mode: Valid(json::mesh::Mode::Triangles),
                targets: None,
            }],
            weights: None,
        });
        let mut n = node("body", Vec3::ZERO, Vec::new());
        n.mesh = Some(mesh);
        n.skin = Some(skin);
        scene_nodes.push(asset.root.push(n));
    }
    let scene = asset.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("rsmt".into()),
        nodes: scene_nodes,
    });
    asset.root.scene = Some(scene);
    asset
}

/// A generated body: vertex positions (metres), weights and joints (4 per vertex, skin joint
/// indices) and triangle indices.
struct Body {
    positions: Vec<f32>,
    weights: Vec<f32>,
    joints: Vec<u16>,
    indices: Vec<u16>,
}

/// One tapered box (an octahedron stretched along the bone) per bone, from a joint's parent to
/// the joint, bound to the parent (skin joint `parent + 1`).
fn body(skel: &Skeleton, rest: &[Vec3]) -> Body {
    let mut b = Body {
        positions: Vec::new(),
        weights: Vec::new(),
        joints: Vec::new(),
        indices: Vec::new(),
    };
    for k in 1..skel.num_joints() {
        let Some(p) = skel.parent(k) else { continue };
        let (a, e) = (rest[p], rest[k]);
        let d = e - a;
        let len = d.length();
        if len < 1e-4 {
            continue;
        }
        let axis = d / len;
        let u = axis.any_orthonormal_vector();
        let v = axis.cross(u);
        let r = (0.15 * len).clamp(0.01, 0.05);
        let m = a + d * 0.25;
        let ring = [m + u * r, m + v * r, m - u * r, m - v * r];
        let base = (b.positions.len() / 3) as u16;
        for q in [a, e].iter().chain(&ring) {
            b.positions.extend_from_slice(&q.to_array());
            b.weights.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            b.joints.extend_from_slice(&[(p + 1) as u16, 0, 0, 0]);
        }
        let centre = m;
        for i in 0..4u16 {
            let (q0, q1) = (2 + i, 2 + (i + 1) % 4);
            for tip in [0u16, 1] {
                let pts = [tip, q0, q1].map(|t| {
                    let o = 3 * (base + t) as usize;
                    Vec3::from_slice(&b.positions[o..o + 3])
                });
                let n = (pts[1] - pts[0]).cross(pts[2] - pts[0]);
                let out = (pts[0] + pts[1] + pts[2]) / 3.0 - centre;
                let tri = if n.dot(out) >= 0.0 {
                    [tip, q0, q1]
                } else {
                    [tip, q1, q0]
                };
                b.indices.extend(tri.map(|t| base + t));
            }
        }
    }
    b
}

/// Model poses (`10 + 4·J` floats each, native metres) as the tracks of
/// [`skeleton_asset`]'s nodes: `root` takes the root's position and rotation, the hips their
/// position relative to it and their local rotation, every other joint its local rotation.
pub fn model_tracks(skel: &Skeleton, poses: &[f32]) -> Tracks {
    let j = skel.num_joints();
    let n = 10 + 4 * j;
    let frames = poses.len() / n;
    let mut t = Tracks {
        nodes: (0..=j).collect(),
        translated: (0..=j).map(|k| k < 2).collect(),
        rotations: Vec::with_capacity(frames * (j + 1)),
        translations: Vec::with_capacity(frames * (j + 1)),
    };
    for p in poses.chunks_exact(n) {
        t.rotations.push(Quat::from_slice(&p[3..7]).normalize());
        t.translations.push(Vec3::from_slice(&p[0..3]));
        for k in 0..j {
            t.rotations
                .push(Quat::from_slice(&p[10 + 4 * k..14 + 4 * k]).normalize());
            let off = if k == 0 {
                Vec3::from_slice(&p[7..10])
            } else {
                skel.offsets[k] / skel.model_per_metre
            };
            t.translations.push(off);
        }
    }
    t
}
