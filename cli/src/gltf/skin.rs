//! A glTF skin as a rig for the runtime's retarget map, and poses between the two: rig poses
//! onto the skin's joint nodes (writing), joint node transforms back to model poses (reading).
//!
//! The rig lives in the scene's frame: glTF's axes are the runtime's native ones (right-handed,
//! +Y up, +Z front) and its unit the scene's (metres in a well-made file; a character whose
//! joints sit under an armature node scaled 0.01 is still metres there). A joint's rig parent is
//! its nearest joint ancestor; its rest is the nodes' own transforms (translation, rotation,
//! scale), everything above it composed in, non-joint nodes included. Scales must be uniform
//! on the joints and every node above them, so that the hierarchy stays rigid.

use glam::{Quat, Vec3};
use rsmt::convention::Convention;
use rsmt::features::{global_to_pose, pose_to_global};
use rsmt::geometry::{quat_apply, quat_inv, quat_mul, quat_normalize};
use rsmt::model::Model;
use rsmt::retarget::{RetargetMap, RetargetOptions, RetargetScratch, Rig};

use super::GltfError;

/// A similarity transform: `x ↦ t + r·(s·x)` (uniform scale `s`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim {
    pub t: Vec3,
    pub r: Quat,
    pub s: f32,
}

impl Sim {
    pub const IDENTITY: Sim = Sim {
        t: Vec3::ZERO,
        r: Quat::IDENTITY,
        s: 1.0,
    };

    /// `self ∘ local`: a child's world transform from its parent's and its own local one.
    pub fn then(self, local: Sim) -> Sim {
        Sim {
            t: self.t + quat_apply(self.r, local.t * self.s),
            r: quat_normalize(quat_mul(self.r, local.r)),
            s: self.s * local.s,
        }
    }

    /// The local transform that puts a child with world transform `world` under `self`.
    pub fn local(self, world: Sim) -> Sim {
        let inv = quat_inv(self.r);
        Sim {
            t: quat_apply(inv, world.t - self.t) / self.s,
            r: quat_normalize(quat_mul(inv, world.r)),
            s: world.s / self.s,
        }
    }
}

/// Relative difference allowed between a node's three scale factors.
const UNIFORM_SCALE_TOLERANCE: f32 = 1e-4;

/// The node hierarchy of a document: parents and rest transforms.
#[derive(Clone, Debug)]
struct Nodes {
    names: Vec<String>,
    parent: Vec<Option<usize>>,
    rest: Vec<Sim>,
    /// The rest scale of each node as written, for the uniformity check.
    scale: Vec<Vec3>,
}

impl Nodes {
    fn new(doc: &::gltf::Document) -> Result<Nodes, GltfError> {
        let n = doc.nodes().len();
        let mut parent = vec![None; n];
        let (mut rest, mut scale, mut names) = (Vec::new(), Vec::new(), Vec::new());
        for node in doc.nodes() {
            for c in node.children() {
                if parent[c.index()].replace(node.index()).is_some() {
                    return Err(GltfError(format!(
                        "node {} is the child of two nodes; a glTF node hierarchy is a tree",
                        c.index()
                    )));
                }
            }
            let (t, r, s) = node.transform().decomposed();
            let q = Quat::from_array(r);
            if !(t.iter().chain(&r).chain(&s).all(|x| x.is_finite()) && q.length() > 0.5) {
                return Err(GltfError(format!(
                    "node {} has a non-finite or degenerate transform",
                    node.index()
                )));
            }
            rest.push(Sim {
                t: Vec3::from_array(t),
                r: quat_normalize(q),
                s: s[0],
            });
            scale.push(Vec3::from_array(s));
            names.push(match node.name() {
                Some(name) if !name.is_empty() => name.to_string(),
                _ => format!("node {}", node.index()),
            });
        }
        Ok(Nodes {
            names,
            parent,
            rest,
            scale,
        })
    }

    /// `node` and its ancestors, root first. Errors on a parent cycle.
    fn chain(&self, node: usize) -> Result<Vec<usize>, GltfError> {
        let mut chain = vec![node];
        while let Some(p) = self.parent[*chain.last().unwrap_or(&node)] {
            if chain.len() > self.parent.len() {
                return Err(GltfError(format!(
                    "node {} is on a parent cycle",
                    self.names[node]
                )));
            }
            chain.push(p);
        }
        chain.reverse();
        Ok(chain)
    }

    fn check_uniform_scale(&self, node: usize, joint: &str) -> Result<(), GltfError> {
        let s = self.scale[node];
        let spread = (s.x - s.y).abs().max((s.x - s.z).abs());
        if !(s.x > 0.0) || spread > UNIFORM_SCALE_TOLERANCE * s.x.abs() {
            let whose = if self.names[node] == joint {
                format!("joint {joint}")
            } else {
                format!("node {} above joint {joint}", self.names[node])
            };
            return Err(GltfError(format!(
                "{whose} has the scale ({}, {}, {}): only a positive uniform scale keeps a \
                 skeleton rigid; apply the scale in the modelling tool (Blender: Object > Apply \
                 > Scale) and export again",
                s.x, s.y, s.z
            )));
        }
        Ok(())
    }
}

/// A glTF skin as a retarget rig: rig bone `k` is the skin's joint `k`.
#[derive(Clone, Debug)]
pub struct SkinRig {
    /// The skin's index and its name (or `skin N`).
    pub skin: usize,
    pub skin_name: String,
    /// Node per rig bone.
    pub joints: Vec<usize>,
    pub rig: Rig,
    /// Per rig bone: its parent bone, its rest offset in that bone's frame (the scene's for a
    /// root bone), scene units.
    parents: Vec<Option<usize>>,
    rest_off: Vec<Vec3>,
    nodes: Nodes,
    /// The joints and every node above them, parents first.
    order: Vec<usize>,
    /// Per node: its rig bone, if it is a joint.
    bone_of_node: Vec<Option<usize>>,
}

impl SkinRig {
    /// The skin named `name`, or the document's only skin. Errors name what the file has.
    pub fn new(doc: &::gltf::Document, name: Option<&str>) -> Result<SkinRig, GltfError> {
        let skins: Vec<::gltf::Skin> = doc.skins().collect();
        let label = |s: &::gltf::Skin| {
            s.name()
                .map_or_else(|| format!("skin {}", s.index()), str::to_string)
        };
        let labels = || skins.iter().map(label).collect::<Vec<_>>().join(", ");
        let skin = match (name, skins.as_slice()) {
            (_, []) => {
                return Err(GltfError(
                    "the file has no skin: it needs a character (a mesh bound to a skeleton), \
                     not only meshes or nodes"
                        .into(),
                ));
            }
            (None, [one]) => one.clone(),
            (None, _) => {
                return Err(GltfError(format!(
                    "the file has {} skins ({}); pick one with --skin NAME",
                    skins.len(),
                    labels()
                )));
            }
            (Some(n), _) => skins
                .iter()
                .find(|s| label(s) == n)
                .cloned()
                .ok_or_else(|| {
                    GltfError(format!(
                        "the file has no skin {n:?}; its skins are: {}",
                        labels()
                    ))
                })?,
        };
        let nodes = Nodes::new(doc)?;
        let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        if joints.is_empty() {
            return Err(GltfError(format!("skin {} has no joints", label(&skin))));
        }
        let mut bone_of_node = vec![None; nodes.parent.len()];
        for (k, &j) in joints.iter().enumerate() {
            if bone_of_node[j].replace(k).is_some() {
                return Err(GltfError(format!(
                    "skin {} lists the joint {} twice",
                    label(&skin),
                    nodes.names[j]
                )));
            }
        }
        // The joints and their ancestors, parents first; uniform scales along every chain.
        let mut order = Vec::new();
        let mut seen = vec![false; nodes.parent.len()];
        for &j in &joints {
            for n in nodes.chain(j)? {
                nodes.check_uniform_scale(n, &nodes.names[j])?;
                if !seen[n] {
                    seen[n] = true;
                    order.push(n);
                }
            }
        }
        let mut world = vec![Sim::IDENTITY; nodes.parent.len()];
        for &n in &order {
            let up = nodes.parent[n].map_or(Sim::IDENTITY, |p| world[p]);
            world[n] = up.then(nodes.rest[n]);
        }
        let mut parents = Vec::with_capacity(joints.len());
        let (mut rot, mut off) = (Vec::new(), Vec::new());
        for &j in &joints {
            let mut up = nodes.parent[j];
            while let Some(p) = up.filter(|&p| bone_of_node[p].is_none()) {
                up = nodes.parent[p];
            }
            let parent_world = up.map_or(Sim::IDENTITY, |p| world[p]);
            let inv = quat_inv(parent_world.r);
            parents.push(up.and_then(|p| bone_of_node[p]));
            rot.push(quat_normalize(quat_mul(inv, world[j].r)));
            off.push(quat_apply(inv, world[j].t - parent_world.t));
        }
        let names: Vec<&str> = joints.iter().map(|&j| nodes.names[j].as_str()).collect();
        let parent_ids: Vec<i32> = parents.iter().map(|p| p.map_or(-1, |p| p as i32)).collect();
        let rot_arr: Vec<[f32; 4]> = rot.iter().map(|q| q.to_array()).collect();
        let off_arr: Vec<[f32; 3]> = off.iter().map(|v| v.to_array()).collect();
        let rig = Rig::new(&names, &parent_ids, &rot_arr, &off_arr, Convention::Native)
            .map_err(|e| GltfError(format!("skin {}: {e}", label(&skin))))?;
        Ok(SkinRig {
            skin: skin.index(),
            skin_name: label(&skin),
            joints,
            rig,
            parents,
            rest_off: off,
            nodes,
            order,
            bone_of_node,
        })
    }

    /// The retarget map from `model`'s skeleton onto this rig, with the bundle's defaults as
    /// the C API builds it. When nothing matches, the error lists the joints the skin has.
    pub fn map(&self, model: &Model) -> Result<RetargetMap, GltfError> {
        let opts = RetargetOptions::for_bundle(model.bundle());
        RetargetMap::new(model.skeleton(), self.rig.clone(), &opts).map_err(|e| {
            let names = self.rig.names();
            let shown: Vec<&str> = names.iter().take(40).map(String::as_str).collect();
            let more = if names.len() > 40 {
                format!(" and {} more", names.len() - 40)
            } else {
                String::new()
            };
            GltfError(format!(
                "skin {} does not fit the model's skeleton: {e}; its {} joints are: {}{more}",
                self.skin_name,
                names.len(),
                shown.join(", ")
            ))
        })
    }

    /// Whether rig bone `b` gets a translation channel: the root bones and the hips.
    pub fn translated(&self, map: &RetargetMap, b: usize) -> bool {
        self.parents[b].is_none() || b == map.rig_hips()
    }

    /// A rig pose (native, scene units; [`rsmt::retarget`]'s layout) → each joint node's local
    /// rotation and translation (rig bone order), the root motion carried by the root bones.
    pub fn node_locals(
        &self,
        map: &RetargetMap,
        rig_pose: &[f32],
        rot: &mut [Quat],
        trans: &mut [Vec3],
    ) {
        let root = Sim {
            t: Vec3::from_slice(&rig_pose[0..3]),
            r: quat_normalize(Quat::from_slice(&rig_pose[3..7])),
            s: 1.0,
        };
        let hips = map.rig_hips();
        let k = self.joints.len();
        // World transforms of the bones: the rig's FK in the root's frame, then the root's.
        let mut bone_world = vec![Sim::IDENTITY; k];
        let mut world = vec![Sim::IDENTITY; self.nodes.parent.len()];
        for &n in &self.order {
            let up = self.nodes.parent[n].map_or(Sim::IDENTITY, |p| world[p]);
            let Some(b) = self.bone_of_node[n] else {
                world[n] = up.then(self.nodes.rest[n]);
                continue;
            };
            let local = Sim {
                t: if b == hips {
                    Vec3::from_slice(&rig_pose[7..10])
                } else {
                    self.rest_off[b]
                },
                r: quat_normalize(Quat::from_slice(&rig_pose[10 + 4 * b..14 + 4 * b])),
                s: 1.0,
            };
            let parent_bone = self.parents[b].map_or(root, |p| bone_world[p]);
            bone_world[b] = parent_bone.then(local);
            world[n] = Sim {
                s: self.scale_of(n, &world),
                ..bone_world[b]
            };
            let l = up.local(world[n]);
            rot[b] = l.r;
            trans[b] = l.t;
        }
    }

    /// The world scale of node `n` (rest; scales are not animated) given its parent's.
    fn scale_of(&self, n: usize, world: &[Sim]) -> f32 {
        self.nodes.parent[n].map_or(1.0, |p| world[p].s) * self.nodes.rest[n].s
    }

    /// The rest local transform of every node.
    pub fn rest_locals(&self) -> &[Sim] {
        &self.nodes.rest
    }

    /// Node names (`node N` for unnamed ones).
    pub fn node_name(&self, n: usize) -> &str {
        &self.nodes.names[n]
    }

    /// Whether node `n` is one of the skin's joints or above one.
    pub fn is_in_skeleton(&self, n: usize) -> bool {
        self.order.contains(&n)
    }

    /// Node local transforms (every node; joints animated) → a model pose (native, metres),
    /// its root re-derived from the hips and facing joints as for a BVH clip.
    pub fn model_pose(
        &self,
        model: &Model,
        map: &RetargetMap,
        locals: &[Sim],
        scratch: &mut RetargetScratch,
        out: &mut [f32],
    ) -> Result<(), GltfError> {
        let mut world = vec![Sim::IDENTITY; self.nodes.parent.len()];
        for &n in &self.order {
            let up = self.nodes.parent[n].map_or(Sim::IDENTITY, |p| world[p]);
            world[n] = up.then(locals[n]);
        }
        // A rig pose with the root at the origin: root bones carry the whole world transform.
        let mut rig_pose = vec![0.0; map.rig_pose_floats()];
        rig_pose[6] = 1.0;
        for (b, &j) in self.joints.iter().enumerate() {
            let g = world[j].r;
            let local = match self.parents[b] {
                Some(p) => quat_mul(quat_inv(world[self.joints[p]].r), g),
                None => g,
            };
            rig_pose[10 + 4 * b..14 + 4 * b].copy_from_slice(&quat_normalize(local).to_array());
        }
        map.from_rig(&rig_pose, out, scratch)
            .map_err(|e| GltfError(e.to_string()))?;
        let hips = world[self.joints[map.rig_hips()]].t / map.scale();
        out[7..10].copy_from_slice(&hips.to_array());
        let skel = model.skeleton();
        let j = skel.num_joints();
        let (mut gpos, mut grot) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
        pose_to_global(skel, out, &mut gpos, &mut grot);
        global_to_pose(skel, &gpos, &grot, out);
        Ok(())
    }
}
