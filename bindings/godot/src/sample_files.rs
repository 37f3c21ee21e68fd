//! Checks on the Godot files in samples/godot that no Godot binary can run here: the
//! `.gdextension` file names this crate's library and API level, the demo rig retargets from
//! the models, and the demo script calls only what the classes register.

use std::collections::BTreeSet;
use std::sync::Arc;

use glam::{Quat, Vec3};
use rsmt::character::{Character, Start};
use rsmt::model::Model;

use crate::rig::{self, RootMode, SkeletonDesc};
use crate::test_support::{godot_fk, godot_fk_frames, repo};

fn read(path: &str) -> String {
    std::fs::read_to_string(repo(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// `key = value` pairs of an INI section (values unquoted).
fn ini_section(text: &str, section: &str) -> Vec<(String, String)> {
    let mut inside = false;
    let mut out = Vec::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with(';') || line.is_empty() {
            continue;
        }
        if line.starts_with('[') {
            inside = line == format!("[{section}]");
            continue;
        }
        if inside && let Some((k, v)) = line.split_once('=') {
            out.push((k.trim().to_string(), v.trim().trim_matches('"').to_string()));
        }
    }
    out
}

#[test]
fn gdextension_file_matches_the_crate() {
    let text = read("samples/godot/addons/rsmt/rsmt.gdextension");
    let conf = ini_section(&text, "configuration");
    let get = |k: &str| conf.iter().find(|(a, _)| a == k).map(|(_, v)| v.as_str());
    // gdext's default entry symbol (lib.rs does not override it).
    assert_eq!(get("entry_symbol"), Some("gdext_rust_init"));
    // The API level the crate is built against by default is the oldest Godot it loads in.
    let manifest = read("bindings/godot/Cargo.toml");
    let api = manifest
        .lines()
        .find(|l| l.starts_with("default = ["))
        .and_then(|l| l.split("\"api-").nth(1))
        .and_then(|s| s.split('"').next())
        .expect("bindings/godot/Cargo.toml's default features select an api-4-x level");
    assert_eq!(
        get("compatibility_minimum"),
        Some(api.replace('-', ".").as_str())
    );
    let libs = ini_section(&text, "libraries");
    let crate_name = env!("CARGO_CRATE_NAME");
    for platform in ["linux", "windows", "macos"] {
        for build in ["debug", "release"] {
            let file = libs
                .iter()
                .find(|(k, _)| k.starts_with(&format!("{platform}.{build}")))
                .map(|(_, v)| v.clone())
                .unwrap_or_else(|| panic!("no {platform}.{build} library"));
            let want = match platform {
                "linux" => format!("lib{crate_name}.so"),
                "windows" => format!("{crate_name}.dll"),
                _ => format!("lib{crate_name}.dylib"),
            };
            assert_eq!(
                file,
                format!("res://addons/rsmt/bin/{want}"),
                "{platform}.{build}"
            );
        }
    }
}

/// The Skeleton3D bones of a .tscn scene (`bones/N/name|parent|rest`).
fn tscn_skeleton(text: &str) -> SkeletonDesc {
    let mut d = SkeletonDesc::default();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix("bones/") else {
            continue;
        };
        let (idx, rest) = rest.split_once('/').unwrap();
        let i: usize = idx.parse().unwrap();
        let (key, value) = rest.split_once(" = ").unwrap();
        if i == d.names.len() {
            d.names.push(String::new());
            d.parents.push(-1);
            d.rest_positions.push(Vec3::ZERO);
            d.rest_rotations.push(Quat::IDENTITY);
        }
        match key {
            "name" => d.names[i] = value.trim_matches('"').to_string(),
            "parent" => d.parents[i] = value.parse().unwrap(),
            "rest" => {
                let v: Vec<f32> = value
                    .trim_start_matches("Transform3D(")
                    .trim_end_matches(')')
                    .split(',')
                    .map(|x| x.trim().parse().unwrap())
                    .collect();
                // Row-major basis, then the origin (Godot's text format).
                let m = glam::Mat3::from_cols_array(&[
                    v[0], v[3], v[6], v[1], v[4], v[7], v[2], v[5], v[8],
                ]);
                d.rest_rotations[i] = Quat::from_mat3(&m);
                d.rest_positions[i] = Vec3::new(v[9], v[10], v[11]);
            }
            _ => {}
        }
    }
    d
}

/// The demo scene's rig.
pub(crate) fn demo_skeleton() -> SkeletonDesc {
    tscn_skeleton(&read("samples/godot/demo/demo.tscn"))
}

/// The demo rig (Godot humanoid-profile names, A-pose, a Root bone, finger bones) driven by
/// the bundle at `path`: every humanoid bone gets a joint, Root and the fingers keep their
/// rest, and the retargeted start pose stands upright on the ground, left hand on the left,
/// and (`level_feet`, for a trained model whose start pose is a person standing) both feet at
/// one height.
fn demo_rig_retargets_from(path: &str, level_feet: bool) {
    let skel = demo_skeleton();
    assert_eq!(skel.names.len(), 25);
    let bone = |n: &str| skel.names.iter().position(|b| b == n).unwrap();
    {
        let model = Arc::new(Model::from_file(repo(path)).unwrap());
        let map = Arc::new(
            skel.retarget_map(&model, Vec::new(), None, rsmt::retarget::Reference::Auto)
                .unwrap(),
        );
        for name in rsmt::retarget::NameFamily::UnityHumanoid.slot_names() {
            assert!(
                map.source_joint(bone(name)).is_some(),
                "{path}: {name} undriven"
            );
        }
        for name in ["Root", "LeftIndexProximal", "RightIndexProximal"] {
            assert!(
                map.source_joint(bone(name)).is_none(),
                "{path}: {name} driven"
            );
        }
        let n = model.manifest().pose_floats();
        let start = model.manifest().starts[0].clone();
        let (_, clip) = model.bundle().start_clip(&start).unwrap();
        let mut h = clip.to_vec();
        rig::rebase_history(&mut h, n);
        let ch = Character::new(Arc::clone(&model), Start::History(&h), 1).unwrap();
        let mut rig_pose = vec![0.0; map.rig_pose_floats()];
        rig::pose_io(&map)
            .from_model(ch.current_pose(), &mut rig_pose)
            .unwrap();
        let mut poses = Vec::new();
        rig::bone_poses(
            &skel,
            map.rig_hips(),
            &rig_pose,
            RootMode::InBones,
            &mut poses,
        )
        .unwrap();
        let g = godot_fk(&skel, &poses);
        let (hips, head) = (g[bone("Hips")], g[bone("Head")]);
        let (lf, rf) = (g[bone("LeftFoot")], g[bone("RightFoot")]);
        assert!(
            head.y > hips.y + 0.3,
            "{path}: head {head} over hips {hips}"
        );
        assert!(hips.y > 0.6 && hips.y < 1.2, "{path}: hips at {hips}");
        assert!(lf.y < 0.25 && rf.y < 0.25, "{path}: feet at {lf}, {rf}");
        // A hips bone turned about the forward axis lifts one leg (18 cm with the Bandai Namco
        // model before the core derived its hips rest frame from the skeleton).
        if level_feet {
            assert!((lf.y - rf.y).abs() < 0.05, "{path}: feet at {lf}, {rf}");
        }
        assert!(
            Vec3::new(hips.x, 0.0, hips.z).length() < 0.3,
            "{path}: hips at {hips}"
        );
        // Left is +X on a character facing +Z.
        let (lh, rh) = (g[bone("LeftHand")], g[bone("RightHand")]);
        assert!(lh.x > rh.x, "{path}: left hand {lh}, right hand {rh}");
        // Standing, every driven bone below the hips has moved from its rest, relative to its
        // parent, by a pure swing onto its new direction: no bone is rolled about its own axis
        // (170° in the legs and forearms before the map matched the rig's rest against the
        // model standing rather than its skeleton's rest). Bones without a driven child (a hand
        // whose only child is an undriven finger) carry their parent's motion; those with
        // several (the upper chest) take the best fit of their children's directions.
        if level_feet {
            assert_eq!(map.reference(), rsmt::retarget::Reference::Upright);
        }
        if map.reference() != rsmt::retarget::Reference::Upright {
            return;
        }
        let posed = godot_fk_frames(&skel, &poses).1;
        let (rest_pos, rest) = godot_fk_frames(&skel, &rest_poses(&skel));
        let mut worst = (0.0f32, "");
        for (b, name) in skel.names.iter().enumerate() {
            let driven: Vec<usize> = (0..skel.names.len())
                .filter(|&c| skel.parents[c] == b as i32 && map.source_joint(c).is_some())
                .collect();
            let [child] = driven[..] else { continue };
            let parent = skel.parents[b];
            if map.source_joint(b).is_none() || b == map.rig_hips() || parent < 0 {
                continue;
            }
            let change = posed[b] * rest[b].inverse();
            let carried = posed[parent as usize] * rest[parent as usize].inverse();
            let own = change * carried.inverse();
            let from = carried * (rest_pos[child] - rest_pos[b]).normalize();
            let swing = Quat::from_rotation_arc(from, own * from);
            let roll = 2.0 * swing.dot(own).abs().min(1.0).acos().to_degrees();
            if roll > worst.0 {
                worst = (roll, name.as_str());
            }
        }
        eprintln!(
            "{path}: the most rolled bone standing: {} {}°",
            worst.1, worst.0
        );
        assert!(worst.0 < 1.0, "{path}: {} rolled {}°", worst.1, worst.0);
    }
}

/// Bone poses that keep every bone at its rest.
fn rest_poses(skel: &SkeletonDesc) -> Vec<rig::BonePose> {
    (0..skel.names.len())
        .map(|k| rig::BonePose {
            bone: k,
            position: None,
            rotation: skel.rest_rotations[k],
        })
        .collect()
}

#[test]
fn demo_rig_retargets_from_the_test_model() {
    demo_rig_retargets_from("tests/fixtures/tiny.rsmt", false);
}

/// The shipped model: its Bandai Namco skeleton has identity rest rotations with the spine
/// along +X, so the core must derive the hips' rest frame from the spine and legs.
#[test]
fn demo_rig_retargets_from_the_bandai_model() {
    demo_rig_retargets_from("models/default.rsmt", true);
}

/// Names registered by a class: `#[func]` and `#[signal]` functions and `#[export]` fields.
fn registered(source: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut pending = false;
    for line in source.lines().map(str::trim) {
        if line.starts_with("#[func]")
            || line.starts_with("#[signal]")
            || line.starts_with("#[export")
        {
            pending = true;
            continue;
        }
        if pending && !line.starts_with("#[") && !line.starts_with("///") {
            let line = line.trim_start_matches("pub ").trim_start_matches("fn ");
            let name: String = line
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            out.insert(name);
            pending = false;
        }
    }
    out
}

/// `receiver.name` uses in a GDScript file.
fn uses(script: &str, receiver: &str) -> BTreeSet<String> {
    let pat = format!("{receiver}.");
    let mut out = BTreeSet::new();
    for (i, _) in script.match_indices(&pat) {
        let before = script[..i].chars().last();
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let name: String = script[i + pat.len()..]
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        out.insert(name);
    }
    out
}

#[test]
fn demo_script_uses_only_registered_members() {
    let script = read("samples/godot/demo/demo.gd");
    for (receiver, file, extra) in [
        ("character", "character.rs", &["connect"][..]),
        ("model", "model.rs", &[][..]),
        ("RsmtWorld", "world.rs", &[][..]),
    ] {
        let names = registered(&read(&format!("bindings/godot/src/classes/{file}")));
        let used = uses(&script, receiver);
        assert!(!used.is_empty(), "demo.gd uses nothing of {receiver}");
        for u in &used {
            assert!(
                names.contains(u) || extra.contains(&u.as_str()),
                "demo.gd uses {receiver}.{u}, which {file} does not register ({names:?})"
            );
        }
    }
}
