//! Retargeting between the model's skeleton and a user's rig. It lives in the core, behind the
//! C API, so that every engine binding shares this one tested implementation.
//!
//! A [`Rig`] describes the user's skeleton as the engine stores it: bone names, parents, and
//! each bone's rest local rotation and offset from its parent (a root bone's offset and
//! rotation are relative to the character's root, the object the engine moves). A
//! [`RetargetMap`] pairs the rig's bones with the model's joints and converts poses both ways:
//! [`RetargetMap::to_rig`] for the poses the runtime produces, [`RetargetMap::from_rig`] for
//! the poses the engine hands in (targets, pushed frames, style clips, start histories).
//!
//! **Rig pose layout**: `10 + 4·K` floats for a rig of K bones, like the model's pose: root
//! position (3), root rotation (4, x y z w), then the *local position of the rig's hips bone*
//! (3, in its parent's frame, or the root's when it has no parent; engine code writes it to the
//! hips' local position as is), then one local rotation per rig bone in rig order (4·K).
//! Both layouts here are in the native convention (right-handed, +Y up, +Z front); the C API
//! converts to and from the character's convention around them.
//!
//! **Matching** (in this order, each bone and joint used once): the caller's explicit
//! `(model joint, rig bone)` pairs; then the humanoid slots (hips, neck, head, clavicles, arms,
//! hands, legs, feet, toes) of the name families that [`NameFamily`] knows (Mixamo
//! `mixamorig:LeftArm`, UE Mannequin `upperarm_l`, Unity Humanoid / Godot `LeftUpperArm`,
//! 100STYLE `LeftShoulder`, Bandai Namco `UpperArm_L`), each skeleton's family detected from
//! its names; then the spine joints between the hips and the neck, spread over each other
//! proportionally when the counts differ; then equal names (case, `_`, `-`, `.`, spaces and a
//! `prefix:` ignored). The model's hips (joint 0) must be matched.
//!
//! **Rest-pose compensation**: the rig's rest pose is taken to be the model in a *reference
//! posture* P with global rotations `P_j` (root frame), its bones swung onto the rig's
//! directions. For a matched bone k of joint j, the rig's global rotation (in the root's frame)
//! is `G_j · C_k`, where `G_j` is the model joint's global rotation and
//! `C_k = P_j⁻¹ · A_k⁻¹ · R_k`, with `R_k` the bone's rest global rotation and `A_k` the swing
//! that turns the model's bone direction in P (joint j to the next matched joint down the
//! chain) onto the rig's rest one: the swing of its nearest matched ancestor, then the shortest
//! rotation for what remains, so a bone swings only by what differs from its parent (an arm
//! raised to a T-pose takes its forearm along). So when the model is in P, the rig is in its
//! rest pose but for those swings, roll included; and in any pose every bone points along the
//! model's. A bone with several matched children (hips, upper chest) has its remaining swing
//! fixed by all their directions at once: the rotation that best turns the model's directions
//! to them onto the rig's (least squares, exact when the rig's are the model's turned). Leaves
//! take the swing of their nearest matched ancestor (none for a hips bone without one).
//!
//! The reference ([`Reference`]) is the model's rest pose (all `P_j` identity: right for a rig
//! made from the model's own skeleton) or its upright pose ([`RetargetOptions::upright`], the
//! last frame of its `stand` start: right for a rig resting in a T- or A-pose). By default the
//! nearer of the two to the rig's rest pose is used. The roll matters because joint positions
//! can't show it but a skinned mesh does: the Bandai Namco skeleton's rest pose has every bone
//! along ±X (spine and left limbs +X, right limbs −X), so swinging its rest onto an upright
//! rig's leaves forearms and legs twisted by up to 180°.
//! Rig bones without a joint keep their rest local rotation (fingers, twist bones, a `root`
//! bone); model joints without a bone get the identity (their rest) on the way in.
//!
//! **Scale**: positions (root, hips) are multiplied by the rig's `scale` on the way out and
//! divided on the way in, so a rig `s` times the model's size walks `s` times as far per step
//! and its feet stay planted. By default `scale` is the rig's rest hip height over the model's.
//!
//! A rig that is the model's skeleton in other rest frames and another size therefore gets the
//! model's world-space motion, scaled (the tests hold it to 1 mm).
//!
//! The parts, in the order [`RetargetMap::new`] uses them: `rig` (the [`Rig`] description),
//! `names` (the humanoid name tables, [`NameFamily`]), `matching` (bones to joints), `rest`
//! (rest-pose compensation, [`Reference`]) and `map` (the [`RetargetMap`] and its conversions).

mod map;
mod matching;
mod names;
mod rest;
mod rig;
#[cfg(test)]
mod tests;

pub use map::{RetargetMap, RetargetOptions, RetargetScratch};
pub use names::{NameFamily, normalize_name};
pub use rest::Reference;
pub use rig::Rig;
