//! glTF out and in on the tiny fixture bundle: the model's skeleton written and read back, a
//! Mixamo-named character in centimetres (built here, with rest frames unlike the model's)
//! baked onto and read back, and hostile files refused with errors that name the problem.

use std::collections::BTreeMap;
use std::sync::Arc;

use glam::{Quat, Vec3};
use gltf_json as json;
use json::validation::Checked::Valid;
use rsmt::character::{Character as Runtime, Start, StepFlags};
use rsmt::features::pose_to_global;
use rsmt::model::Model;
use rsmt_cli::gltf::{self, Asset, Character, Sim};

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tiny.rsmt");

fn model() -> Arc<Model> {
    Arc::new(Model::from_bytes(&std::fs::read(FIXTURE).unwrap()).unwrap())
}

/// A 40-frame transition of the fixture model from its first start clip, context included.
fn transition(model: &Arc<Model>) -> Vec<f32> {
    let n = model.layout().pose;
    let m = model.manifest();
    let (frames, clip) = model.bundle().start_clip(&m.starts[0]).unwrap();
    let context = clip[(frames - 10) * n..frames * n].to_vec();
    let mut ch = Runtime::new(model.clone(), Start::History(&context), 3).unwrap();
    let mut target = context[9 * n..].to_vec();
    target[2] += 2.0;
    ch.set_target(&target, None, None, 40.0 / model.layout().fps)
        .unwrap();
    let mut poses = context;
    let mut out = vec![0.0; n];
    loop {
        let f = ch.step(&mut out).unwrap();
        poses.extend_from_slice(&out);
        if f.contains(StepFlags::ARRIVED) {
            return poses;
        }
    }
}

/// World joint positions (metres) of model poses, frame-major.
fn world(model: &Model, poses: &[f32]) -> Vec<Vec3> {
    let skel = model.skeleton();
    let j = skel.num_joints();
    let (mut p, mut r) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
    let mut out = Vec::new();
    for pose in poses.chunks_exact(model.layout().pose) {
        pose_to_global(skel, pose, &mut p, &mut r);
        out.extend(p.iter().map(|x| *x / skel.model_per_metre));
    }
    out
}

fn max_distance(a: &[Vec3], b: &[Vec3]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| x.distance(*y))
        .fold(0.0, f32::max)
}

/// The keys of every channel of animation `anim`, read with the `gltf` crate alone:
/// `(node, is_rotation) → (times, values)`.
fn channels(bytes: &[u8], anim: usize) -> BTreeMap<(usize, bool), (Vec<f32>, Vec<f32>)> {
    let ::gltf::Gltf { document, blob } = ::gltf::Gltf::from_slice(bytes).unwrap();
    // What this crate writes has one buffer, the binary chunk.
    let buffers = [blob.unwrap()];
    let a = document.animations().nth(anim).unwrap();
    let mut out = BTreeMap::new();
    for ch in a.channels() {
        assert_eq!(
            ch.sampler().interpolation(),
            ::gltf::animation::Interpolation::Linear
        );
        let r = ch.reader(|b| Some(&buffers[b.index()]));
        let times: Vec<f32> = r.read_inputs().unwrap().collect();
        let (rot, values): (bool, Vec<f32>) = match r.read_outputs().unwrap() {
            ::gltf::animation::util::ReadOutputs::Rotations(q) => {
                (true, q.into_f32().flatten().collect())
            }
            ::gltf::animation::util::ReadOutputs::Translations(t) => (false, t.flatten().collect()),
            _ => panic!("only rotations and translations are written"),
        };
        out.insert((ch.target().node().index(), rot), (times, values));
    }
    out
}

fn back_doc(glb: &[u8]) -> ::gltf::Document {
    ::gltf::Gltf::from_slice(glb).unwrap().document
}

#[test]
fn the_models_skeleton_round_trips_through_glb_and_gltf() {
    let model = model();
    let skel = model.skeleton();
    let j = skel.num_joints();
    let n = model.layout().pose;
    let poses = transition(&model);
    let frames = poses.len() / n;
    let fps = model.layout().fps;
    for mesh in [true, false] {
        let asset = gltf::native_bake(&model, &poses, fps, mesh);
        let glb = asset.to_glb().unwrap();
        let back = Asset::from_slice(&glb, None).unwrap();
        let doc = back.document().unwrap();
        // One node per joint under `root`, with rest offsets in metres; one skin over them.
        assert_eq!(doc.nodes().len(), j + 1 + mesh as usize);
        assert_eq!(doc.meshes().len(), mesh as usize);
        let skin = doc.skins().next().unwrap();
        assert_eq!(skin.joints().count(), j + 1);
        for (k, node) in doc.nodes().skip(1).take(j).enumerate() {
            assert_eq!(node.name(), Some(skel.names[k].as_str()));
            let (t, r, _) = node.transform().decomposed();
            let off = skel.offsets[k] / skel.model_per_metre;
            assert!(Vec3::from_array(t).distance(off) < 1e-6);
            assert_eq!(r, [0.0, 0.0, 0.0, 1.0]);
        }
        // Every joint rotates, root and hips translate; keys at frame / fps seconds; the same
        // transforms as the poses within 1e-5.
        let ch = channels(&glb, 0);
        assert_eq!(ch.len(), j + 1 + 2);
        for ((node, rot), (times, values)) in &ch {
            assert_eq!(times.len(), frames);
            for (f, t) in times.iter().enumerate() {
                assert!((t - f as f32 / fps).abs() < 1e-6);
            }
            for (f, pose) in poses.chunks_exact(n).enumerate() {
                let want: Vec<f32> = match (*node, *rot) {
                    (0, true) => pose[3..7].to_vec(),
                    (0, false) => pose[0..3].to_vec(),
                    (1, false) => pose[7..10].to_vec(),
                    (k, true) => pose[10 + 4 * (k - 1)..14 + 4 * (k - 1)].to_vec(),
                    (k, false) => panic!("joint node {k} is translated"),
                };
                let got = &values[f * want.len()..(f + 1) * want.len()];
                let d = if *rot {
                    let (a, b) = (Quat::from_slice(&want).normalize(), Quat::from_slice(got));
                    (1.0 - a.dot(b).abs()).max(0.0)
                } else {
                    Vec3::from_slice(&want).distance(Vec3::from_slice(got))
                };
                assert!(d < 1e-5, "node {node} frame {f}: {want:?} vs {got:?}");
            }
        }
        // .gltf + .bin holds the same document.
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("gltf-native");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t t.gltf");
        asset.write(&path).unwrap();
        assert!(dir.join("t t.bin").is_file());
        let text = Asset::read(&path).unwrap();
        assert_eq!(text.buffers, back.buffers);
        // and so does one whose buffer is a data URI
        let mut root = text.root.clone();
        use base64::Engine;
        let b64 = base64::engine::general_purpose::STANDARD.encode(&text.buffers[0]);
        root.buffers[0].uri = Some(format!("data:application/octet-stream;base64,{b64}"));
        let inline = json::serialize::to_vec(&root).unwrap();
        assert_eq!(
            Asset::from_slice(&inline, None).unwrap().buffers,
            back.buffers
        );
        // Read back as a clip (through the skin's retarget map): the same joint positions.
        let c = Character::new(back, None, &model).unwrap();
        let clip = c.clip(&model).unwrap();
        assert_eq!(clip.frames, frames);
        assert!((clip.fps - fps).abs() < 1e-3);
        let e = max_distance(&world(&model, &clip.poses), &world(&model, &poses));
        assert!(e < 1e-5, "clip read back: {e} m");
    }
}

/// The fixture's joints (xsens23) by their Mixamo names.
const MIXAMO: [(&str, &str); 23] = [
    ("Hips", "mixamorig:Hips"),
    ("LeftHip", "mixamorig:LeftUpLeg"),
    ("LeftKnee", "mixamorig:LeftLeg"),
    ("LeftAnkle", "mixamorig:LeftFoot"),
    ("LeftToe", "mixamorig:LeftToeBase"),
    ("RightHip", "mixamorig:RightUpLeg"),
    ("RightKnee", "mixamorig:RightLeg"),
    ("RightAnkle", "mixamorig:RightFoot"),
    ("RightToe", "mixamorig:RightToeBase"),
    ("Chest", "mixamorig:Spine"),
    ("Chest2", "mixamorig:Spine1"),
    ("Chest3", "mixamorig:Spine2"),
    ("Chest4", "mixamorig:Spine3"),
    ("Neck", "mixamorig:Neck"),
    ("Head", "mixamorig:Head"),
    ("LeftCollar", "mixamorig:LeftShoulder"),
    ("LeftShoulder", "mixamorig:LeftArm"),
    ("LeftElbow", "mixamorig:LeftForeArm"),
    ("LeftWrist", "mixamorig:LeftHand"),
    ("RightCollar", "mixamorig:RightShoulder"),
    ("RightShoulder", "mixamorig:RightArm"),
    ("RightElbow", "mixamorig:RightForeArm"),
    ("RightWrist", "mixamorig:RightHand"),
];

fn plain_node(name: &str) -> json::Node {
    json::Node {
        camera: None,
        children: None,
        extensions: None,
        extras: Default::default(),
        matrix: None,
        mesh: None,
        name: Some(name.into()),
        rotation: None,
        scale: None,
        translation: None,
        skin: None,
        weights: None,
    }
}

/// A Mixamo-named character built from the model's skeleton: an `Armature` node scaled 0.01
/// and turned, joints in centimetres with rest frames turned every which way (so unlike the
/// model's), standing in the model's upright posture; a one-triangle mesh bound to the skin,
/// a material and an extension the bake must leave alone.
fn mixamo_character(model: &Model) -> Asset {
    let skel = model.skeleton();
    let j = skel.num_joints();
    let upright = model.bundle().upright_pose().unwrap().to_vec();
    // At the origin, facing +Z, the hips at the model's rest height (so that the automatic
    // scale, the rest hip heights' ratio, is 1: this rig is the model's size).
    let mut standing = upright.clone();
    standing[0..3].copy_from_slice(&[0.0, 0.0, 0.0]);
    standing[3..7].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    standing[7..10].copy_from_slice(&(skel.offsets[0] / skel.model_per_metre).to_array());
    let (mut gp, mut gr) = (vec![Vec3::ZERO; j], vec![Quat::IDENTITY; j]);
    pose_to_global(skel, &standing, &mut gp, &mut gr);
    let armature = Sim {
        t: Vec3::new(0.0, 0.0, 0.0),
        r: Quat::from_rotation_y(0.3),
        s: 0.01,
    };
    // World rest transforms: the posture's positions, frames turned by a fixed pattern.
    let world: Vec<Sim> = (0..j)
        .map(|k| Sim {
            t: gp[k] / skel.model_per_metre,
            r: Quat::from_euler(
                glam::EulerRot::YXZ,
                0.7 * k as f32,
                0.4,
                -0.9 + 0.2 * k as f32,
            ),
            s: 0.01,
        })
        .collect();
    let mut root = json::Root::default();
    let mut arm = plain_node("Armature");
    arm.rotation = Some(json::scene::UnitQuaternion(armature.r.to_array()));
    arm.scale = Some([0.01; 3]);
    arm.children = Some(vec![json::Index::new(1)]);
    root.push(arm);
    for k in 0..j {
        let name = MIXAMO.iter().find(|m| m.0 == skel.names[k]).unwrap().1;
        let parent = skel.parent(k).map_or(armature, |p| world[p]);
        let l = parent.local(world[k]);
        let mut node = plain_node(name);
        node.translation = Some(l.t.to_array());
        node.rotation = Some(json::scene::UnitQuaternion(l.r.to_array()));
        let children: Vec<_> = skel.children[k]
            .iter()
            .map(|&c| json::Index::new(c as u32 + 1))
            .collect();
        node.children = (!children.is_empty()).then_some(children);
        root.push(node);
    }
    // One triangle at the hips, bound to them.
    let mut asset = Asset::new(root);
    let mut data: Vec<u8> = Vec::new();
    let positions = [0.0f32, 0.9, 0.0, 0.1, 0.9, 0.0, 0.0, 1.0, 0.0];
    data.extend(positions.iter().flat_map(|x| x.to_le_bytes()));
    data.extend([0u16; 12].iter().flat_map(|x| x.to_le_bytes()));
    data.extend(
        [1.0f32, 0.0, 0.0, 0.0]
            .repeat(3)
            .iter()
            .flat_map(|x| x.to_le_bytes()),
    );
    let buffer = asset.push_buffer(data);
    use json::accessor::{ComponentType, Type};
    let pos = asset.push_f32_accessor(buffer, 0, &positions, Type::Vec3);
    let jts = asset.push_accessor(buffer, 36, 3, ComponentType::U16, Type::Vec4);
    let wts = asset.push_accessor(buffer, 60, 3, ComponentType::F32, Type::Vec4);
    let material = asset.root.push(json::Material {
        name: Some("skin".into()),
        ..Default::default()
    });
    let mesh = asset.root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("body".into()),
        primitives: vec![json::mesh::Primitive {
            attributes: BTreeMap::from([
                (Valid(json::mesh::Semantic::Positions), pos),
                (Valid(json::mesh::Semantic::Joints(0)), jts),
                (Valid(json::mesh::Semantic::Weights(0)), wts),
            ]),
            extensions: None,
            extras: Default::default(),
            indices: None,
            material: Some(material),
            mode: Valid(json::mesh::Mode::Triangles),
            targets: None,
        }],
        weights: None,
    });
    let skin = asset.root.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: None,
        joints: (1..=j as u32).map(json::Index::new).collect(),
        name: Some("hero".into()),
        skeleton: Some(json::Index::new(1)),
    });
    let mut body = plain_node("body");
    body.mesh = Some(mesh);
    body.skin = Some(skin);
    body.extensions = Some(json::extensions::scene::Node {
        others: serde_json::from_str(r#"{"EXT_rsmt_test": {"kept": true}}"#).unwrap(),
        ..Default::default()
    });
    let body = asset.root.push(body);
    asset.root.extensions_used = vec!["EXT_rsmt_test".into()];
    let scene = asset.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: vec![json::Index::new(0), body],
    });
    asset.root.scene = Some(scene);
    asset
}

#[test]
fn a_mixamo_character_in_centimetres_gets_the_bake_and_keeps_the_rest() {
    let model = model();
    let n = model.layout().pose;
    let poses = transition(&model);
    let frames = poses.len() / n;
    let input = Asset::from_slice(&mixamo_character(&model).to_glb().unwrap(), None).unwrap();
    let c = Character::new(input.clone(), None, &model).unwrap();
    assert_eq!(c.rig.skin_name, "hero");
    assert_eq!(c.map.matched_bones(), 23);
    // Scene units are metres under the 0.01 armature: the rig is the model's size.
    assert!((c.map.scale() - 1.0).abs() < 1e-4, "{}", c.map.scale());
    let out = c.bake(&poses, model.layout().fps).unwrap();
    let glb = out.to_glb().unwrap();
    let back = Asset::from_slice(&glb, None).unwrap();
    // Meshes, materials, skins, nodes, scenes and the extension as they were; one animation more.
    let (a, b) = (&input.root, &back.root);
    let js = |x: &dyn Fn(&json::Root) -> String| (x(a), x(b));
    for (what, (x, y)) in [
        (
            "meshes",
            js(&|r| json::serialize::to_string(&r.meshes).unwrap()),
        ),
        (
            "materials",
            js(&|r| json::serialize::to_string(&r.materials).unwrap()),
        ),
        (
            "skins",
            js(&|r| json::serialize::to_string(&r.skins).unwrap()),
        ),
        (
            "nodes",
            js(&|r| json::serialize::to_string(&r.nodes).unwrap()),
        ),
        (
            "scenes",
            js(&|r| json::serialize::to_string(&r.scenes).unwrap()),
        ),
    ] {
        assert_eq!(x, y, "{what}");
    }
    assert!(
        json::serialize::to_string(&b.nodes)
            .unwrap()
            .contains("EXT_rsmt_test")
    );
    assert_eq!(b.extensions_used, ["EXT_rsmt_test"]);
    assert_eq!(a.animations.len() + 1, b.animations.len());
    let ch = channels(&glb, 0);
    // every joint rotates, the hips (the only root bone) translate
    assert_eq!(ch.len(), 23 + 1);
    assert!(ch.values().all(|(t, _)| t.len() == frames));
    // The file's own forward kinematics (node matrices, armature included) puts each joint
    // where the model's joint is, within 1 mm.
    let doc = back_doc(&glb);
    let want = world(&model, &poses);
    let skel = model.skeleton();
    let mut worst = 0.0f32;
    for f in 0..frames {
        let mut m = vec![glam::Mat4::IDENTITY; doc.nodes().len()];
        for node in doc.nodes() {
            let (t, r, sc) = node.transform().decomposed();
            let (mut t, mut r) = (Vec3::from_array(t), Quat::from_array(r));
            if let Some((_, v)) = ch.get(&(node.index(), true)) {
                r = Quat::from_slice(&v[4 * f..]);
            }
            if let Some((_, v)) = ch.get(&(node.index(), false)) {
                t = Vec3::from_slice(&v[3 * f..]);
            }
            m[node.index()] =
                glam::Mat4::from_scale_rotation_translation(Vec3::from_array(sc), r, t);
        }
        // parents come before children in this file
        for node in doc.nodes() {
            for c in node.children() {
                m[c.index()] = m[node.index()] * m[c.index()];
            }
        }
        for k in 0..skel.num_joints() {
            let p = m[k + 1].transform_point3(Vec3::ZERO);
            worst = worst.max(p.distance(want[f * skel.num_joints() + k]));
        }
    }
    assert!(
        worst < 1e-3,
        "the file's joints: {worst} m from the model's"
    );
    // The character's joints follow the model's joints in the world within 1 mm: its clip read
    // back through the same skin is the bake.
    let c2 = Character::new(back, None, &model).unwrap();
    let clip = c2.clip(&model).unwrap();
    assert_eq!(clip.frames, frames);
    let e = max_distance(&world(&model, &clip.poses), &world(&model, &poses));
    assert!(e < 1e-3, "through the character: {e} m");
}

/// The error of reading `asset` as a character (and its clip), as text.
fn refused(asset: &Asset, skin: Option<&str>) -> String {
    refused_glb(&asset.to_glb().unwrap(), skin)
}

/// `asset` as GLB bytes with its JSON changed by `edit` after writing (past the writer's checks).
fn edited_glb(asset: &Asset, edit: impl Fn(&mut json::Root)) -> Vec<u8> {
    let glb = asset.to_glb().unwrap();
    let g = ::gltf::binary::Glb::from_slice(&glb).unwrap();
    let mut root = json::Root::from_slice(&g.json).unwrap();
    edit(&mut root);
    let json = json::serialize::to_vec(&root).unwrap();
    ::gltf::binary::Glb {
        header: g.header,
        json: json.into(),
        bin: g.bin,
    }
    .to_vec()
    .unwrap()
}

fn refused_glb(glb: &[u8], skin: Option<&str>) -> String {
    let model = model();
    match Asset::from_slice(glb, None)
        .and_then(|a| Character::new(a, skin, &model))
        .and_then(|c| c.clip(&model))
    {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}

fn contains_all(msg: &str, needles: &[&str]) {
    for n in needles {
        assert!(msg.contains(n), "{n:?} missing from {msg:?}");
    }
}

/// The Mixamo character with the bake added, as an asset.
fn baked_character(model: &Arc<Model>) -> Asset {
    let c = Character::new(mixamo_character(model), None, model).unwrap();
    c.bake(&transition(model), model.layout().fps).unwrap()
}

#[test]
fn characters_without_one_usable_skin_are_refused_with_what_the_file_has() {
    let model = model();
    // no skin
    let mut a = mixamo_character(&model);
    a.root.skins.clear();
    a.root.nodes.last_mut().unwrap().skin = None;
    contains_all(&refused(&a, None), &["no skin"]);
    // two skins and no --skin; with it, the named one
    let mut a = baked_character(&model);
    let mut other = a.root.skins[0].clone();
    other.name = Some("other".into());
    a.root.push(other);
    contains_all(
        &refused(&a, None),
        &["2 skins (hero, other)", "--skin NAME"],
    );
    contains_all(
        &refused(&a, Some("villain")),
        &["no skin \"villain\"", "hero, other"],
    );
    let glb = a.to_glb().unwrap();
    let c = Character::new(
        Asset::from_slice(&glb, None).unwrap(),
        Some("other"),
        &model,
    )
    .unwrap();
    assert_eq!(c.rig.skin_name, "other");
    // nothing the retarget map can match: the error lists the joints found
    let mut a = mixamo_character(&model);
    for (k, node) in a.root.nodes.iter_mut().enumerate().skip(1).take(23) {
        node.name = Some(format!("bone{k}"));
    }
    contains_all(
        &refused(&a, None),
        &[
            "does not fit the model's skeleton",
            "hips",
            "23 joints are: bone1, bone2",
        ],
    );
    // a non-uniform scale on a joint, and on the armature above the joints
    let mut a = mixamo_character(&model);
    a.root.nodes[3].scale = Some([1.0, 2.0, 1.0]);
    contains_all(
        &refused(&a, None),
        &[
            "joint mixamorig:LeftLeg has the scale (1, 2, 1)",
            "uniform scale",
        ],
    );
    let mut a = mixamo_character(&model);
    a.root.nodes[0].scale = Some([0.01, 0.01, 0.02]);
    contains_all(
        &refused(&a, None),
        &["node Armature above joint mixamorig:Hips"],
    );
}

#[test]
fn clips_with_sparse_unsupported_or_broken_data_are_refused() {
    use json::accessor::{ComponentType, IndexComponentType, Type, sparse};
    let model = model();
    let baked = baked_character(&model);
    // The baked file reads back.
    let glb = baked.to_glb().unwrap();
    let c = Character::new(Asset::from_slice(&glb, None).unwrap(), None, &model).unwrap();
    assert!(c.clip(&model).unwrap().frames > 40);
    let rotation_output = |a: &Asset| {
        let anim = a.root.animations.last().unwrap();
        anim.samplers[anim.channels[0].sampler.value()]
            .output
            .value()
    };
    // a sparse rotation track
    let mut a = baked.clone();
    let out = rotation_output(&a);
    let view = a.root.accessors[out].buffer_view.unwrap();
    a.root.accessors[out].sparse = Some(sparse::Sparse {
        count: 1u64.into(),
        indices: sparse::Indices {
            buffer_view: view,
            byte_offset: 0u64.into(),
            component_type: Valid(IndexComponentType(ComponentType::U16)),
            extensions: None,
            extras: Default::default(),
        },
        values: sparse::Values {
            buffer_view: view,
            byte_offset: 0u64.into(),
            extensions: None,
            extras: Default::default(),
        },
        extensions: None,
        extras: Default::default(),
    });
    contains_all(
        &refused(&a, None),
        &[
            &format!("accessor {out}"),
            "is sparse, which is not supported",
        ],
    );
    // rotations as three floats
    let mut a = baked.clone();
    a.root.accessors[out].type_ = Valid(Type::Vec3);
    contains_all(&refused(&a, None), &["not a supported Rotation type"]);
    // rotations as unnormalised bytes
    let mut a = baked.clone();
    a.root.accessors[out].component_type =
        Valid(json::accessor::GenericComponentType(ComponentType::U8));
    contains_all(&refused(&a, None), &["not a supported Rotation type"]);
    // cubic-spline keys
    let mut a = baked.clone();
    a.root.animations.last_mut().unwrap().samplers[0].interpolation =
        Valid(json::animation::Interpolation::CubicSpline);
    contains_all(&refused(&a, None), &["cubic-spline"]);
    // a binary chunk shorter than the buffer's byteLength
    let glb = baked.to_glb().unwrap();
    let g = ::gltf::binary::Glb::from_slice(&glb).unwrap();
    let bin = g.bin.unwrap();
    let cut = ::gltf::binary::Glb {
        header: g.header,
        json: g.json,
        bin: Some(bin[..bin.len() / 2].to_vec().into()),
    }
    .to_vec()
    .unwrap();
    let e = Asset::from_slice(&cut, None).unwrap_err().to_string();
    contains_all(&e, &["broken buffer", "buffer 0 holds", "byteLength says"]);
    // keys past the end of their data
    let mut a = baked.clone();
    let anim = a.root.animations.last().unwrap();
    let sampler = &anim.samplers[anim.channels[0].sampler.value()];
    let (input, out) = (sampler.input.value(), sampler.output.value());
    a.root.accessors[input].count = 100_000u64.into();
    a.root.accessors[out].count = 100_000u64.into();
    let e = refused(&a, None);
    assert!(
        e.contains("invalid glTF") || e.contains("broken buffer"),
        "{e}"
    );
    // indices the gltf crate's validation does not check (or reads before checking)
    let glb = edited_glb(&baked, |r| {
        r.animations[0].channels[0].target.node = json::Index::new(9999)
    });
    contains_all(
        &refused_glb(&glb, None),
        &["invalid glTF: animations[0].channels[0].target.node is out of range"],
    );
    let glb = edited_glb(&baked, |r| {
        let attributes = &mut r.meshes[0].primitives[0].attributes;
        attributes.insert(
            Valid(json::mesh::Semantic::Positions),
            json::Index::new(9999),
        );
    });
    contains_all(
        &refused_glb(&glb, None),
        &["invalid glTF: meshes[0].primitives[0].attributes is out of range"],
    );
    // keys a microsecond apart over a thousand seconds: too many frames to sample
    let mut a = mixamo_character(&model);
    let times = [0.0f32, 1e-6, 2e-6, 1000.0];
    let rotations = [0.0f32, 0.0, 0.0, 1.0].repeat(4);
    let data: Vec<u8> = times
        .iter()
        .chain(&rotations)
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let buffer = a.push_buffer(data);
    let input = a.push_f32_accessor(buffer, 0, &times, Type::Scalar);
    let output = a.push_f32_accessor(buffer, 16, &rotations, Type::Vec4);
    a.root.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        name: Some("jitter".into()),
        samplers: vec![json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output,
        }],
        channels: vec![json::animation::Channel {
            sampler: json::Index::new(0),
            target: json::animation::Target {
                extensions: None,
                extras: Default::default(),
                node: json::Index::new(1),
                path: Valid(json::animation::Property::Rotation),
            },
            extensions: None,
            extras: Default::default(),
        }],
    });
    contains_all(
        &refused(&a, None),
        &["animation jitter spans", "more than the 108000"],
    );
    // not glTF at all
    let e = Asset::from_slice(b"glTF\x02\0\0\0garbage", None)
        .unwrap_err()
        .to_string();
    contains_all(&e, &["not a readable glTF file"]);
}

const BIN: &str = env!("CARGO_BIN_EXE_rsmt");

fn rsmt(args: &[&str], cwd: &std::path::Path) -> std::process::Output {
    let mut all = vec!["bake", "--bundle", FIXTURE, "--quiet"];
    all.extend_from_slice(args);
    std::process::Command::new(BIN)
        .args(&all)
        .current_dir(cwd)
        .output()
        .unwrap()
}

#[test]
fn rsmt_bake_rig_adds_the_bake_and_leaves_the_character_file_alone() {
    let model = model();
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("gltf-cli");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let rig = mixamo_character(&model).to_glb().unwrap();
    std::fs::write(d.join("hero.glb"), &rig).unwrap();
    let ok = |args: &[&str]| {
        let o = rsmt(args, &d);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    ok(&["--rig", "hero.glb", "--out", "t.glb"]);
    ok(&["--rig", "hero.glb", "--out", "t.gltf"]);
    assert_eq!(
        std::fs::read(d.join("hero.glb")).unwrap(),
        rig,
        "the input is unchanged"
    );
    for f in ["t.glb", "t.gltf"] {
        let a = Asset::read(&d.join(f)).unwrap();
        assert_eq!(a.root.animations.len(), 1);
        assert_eq!(a.root.animations[0].name.as_deref(), Some("rsmt"));
    }
    assert!(d.join("t.bin").is_file());
    // the baked character as start, target and style, read through its skin
    ok(&[
        "--rig",
        "hero.glb",
        "--out",
        "u.glb",
        "--start-clip",
        "t.glb",
        "--target-clip",
        "t.glb",
        "--target-frame",
        "45",
        "--style-clip",
        "t.glb",
    ]);
    // the native skeleton's glTF as a clip, into BVH
    ok(&["--out", "n.glb"]);
    ok(&[
        "--out",
        "n.bvh",
        "--start-clip",
        "n.glb",
        "--style-clip",
        "n.glb",
    ]);
    let bad = |args: &[&str], needles: &[&str]| {
        let o = rsmt(args, &d);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(e.lines().count(), 1, "{e}");
        contains_all(&e, needles);
    };
    let cases: [(&[&str], &[&str]); 5] = [
        (
            &["--rig", "hero.glb", "--out", "hero.glb"],
            &["is the --rig file", "never overwritten"],
        ),
        (
            &["--rig", "hero.glb", "--out", "t.bvh"],
            &["--out FILE.glb"],
        ),
        (
            &["--rig", "nobody.glb", "--out", "x.glb"],
            &["nobody.glb: no such file", "--rig"],
        ),
        (
            &["--rig", "n.bvh", "--out", "x.glb"],
            &["n.bvh (--rig): not a readable glTF file"],
        ),
        (
            &["--out", "x.bvh", "--start-clip", "hero.glb"],
            &["hero.glb", "no animation"],
        ),
    ];
    for (args, needles) in cases {
        bad(args, needles);
    }
    assert_eq!(std::fs::read(d.join("hero.glb")).unwrap(), rig);
}
