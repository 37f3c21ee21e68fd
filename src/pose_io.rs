//! Poses in and out of the runtime in a caller's layout: its engine convention
//! ([`crate::convention`]) and, through a retarget map ([`crate::retarget`]), its own rig's
//! bones. The core works on native model poses (metres); [`PoseIo`] converts at the edge, and
//! [`CharacterIo`] is a character whose every pose, velocity and root motion in and out is the
//! caller's. Both convert through pre-sized buffers: a steady-state conversion allocates nothing.
//!
//! With a retarget map, outside poses are rig poses (`10 + 4·K` floats, rig bone order) and
//! lengths are rig lengths: the model's metres times [`RetargetMap::scale`].

use std::sync::Arc;

use glam::{Quat, Vec3};

use crate::character::{Character, RootMotion, StepFlags};
use crate::convention::Convention;
use crate::error::{Error, Result, check_finite};
use crate::features::MIN_QUAT_NORM;
use crate::retarget::{RetargetMap, RetargetScratch};

/// Converts poses between a caller's layout (rig bones through a retarget map, or the model's
/// joints, in its convention) and the model's native layout, with its own buffers.
#[derive(Debug)]
pub struct PoseIo {
    conv: Convention,
    map: Option<Arc<RetargetMap>>,
    scratch: RetargetScratch,
    /// One outside pose (rig layout when retargeted).
    outer: Vec<f32>,
}

fn check_len(what: &str, v: &[f32], want: usize) -> Result<()> {
    if v.len() == want {
        Ok(())
    } else {
        Err(Error::WrongSize(format!(
            "{what}: {} floats, a pose here has {want}",
            v.len()
        )))
    }
}

impl PoseIo {
    /// Poses in `conv`, of the model's joints (`map` `None`) or of a rig's bones.
    pub fn new(conv: Convention, map: Option<Arc<RetargetMap>>) -> PoseIo {
        let (scratch, outer) = match &map {
            Some(m) => (m.scratch(), vec![0.0; m.rig_pose_floats()]),
            None => (RetargetScratch::default(), Vec::new()),
        };
        PoseIo {
            conv,
            map,
            scratch,
            outer,
        }
    }

    pub fn convention(&self) -> Convention {
        self.conv
    }

    pub fn map(&self) -> Option<&Arc<RetargetMap>> {
        self.map.as_ref()
    }

    /// Floats of an outside pose, given the model's.
    pub fn pose_floats(&self, model_pose_floats: usize) -> usize {
        self.map
            .as_ref()
            .map_or(model_pose_floats, |m| m.rig_pose_floats())
    }

    /// Outside lengths per model length: the map's scale, 1 without a map (the convention's
    /// unit is separate).
    pub fn scale(&self) -> f32 {
        self.map.as_ref().map_or(1.0, |m| m.scale())
    }

    /// An outside pose `src` into `dst`, a native model pose.
    pub fn to_model(&mut self, src: &[f32], dst: &mut [f32]) -> Result<()> {
        match &self.map {
            None => {
                check_len("pose", src, dst.len())?;
                dst.copy_from_slice(src);
                if self.conv != Convention::Native {
                    self.conv.pose_from_engine(dst)?;
                }
            }
            Some(m) => {
                check_len("pose", src, self.outer.len())?;
                self.outer.copy_from_slice(src);
                if self.conv != Convention::Native {
                    self.conv.pose_from_engine(&mut self.outer)?;
                }
                m.from_rig(&self.outer, dst, &mut self.scratch)?;
            }
        }
        Ok(())
    }

    /// A native model pose `src` into `dst`, an outside pose.
    pub fn from_model(&mut self, src: &[f32], dst: &mut [f32]) -> Result<()> {
        match &self.map {
            None => {
                check_len("pose", dst, src.len())?;
                dst.copy_from_slice(src);
            }
            Some(m) => m.to_rig(src, dst, &mut self.scratch)?,
        }
        if self.conv != Convention::Native {
            self.conv.pose_to_engine(dst)?;
        }
        Ok(())
    }

    /// `count` outside poses (frame-major) into one vector of native model poses of
    /// `model_floats` floats each.
    pub fn many_to_model(
        &mut self,
        src: &[f32],
        count: usize,
        model_floats: usize,
    ) -> Result<Vec<f32>> {
        let n = self.pose_floats(model_floats);
        check_len("poses", src, count * n)?;
        let mut v = vec![0.0; count * model_floats];
        for (s, d) in src.chunks_exact(n).zip(v.chunks_exact_mut(model_floats)) {
            self.to_model(s, d)?;
        }
        Ok(v)
    }

    /// An outside velocity or displacement (engine units per second, or engine units) in native
    /// model metres.
    pub fn vector_to_model(&self, v: Vec3) -> Vec3 {
        self.conv.pos_from_engine(v) / self.scale()
    }

    /// A native displacement (metres) in outside units.
    pub fn vector_from_model(&self, v: Vec3) -> Vec3 {
        self.conv.pos_to_engine(v * self.scale())
    }
}

/// A character whose poses in and out are a caller's ([`PoseIo`]): targets, pushed frames,
/// steps, root motion and placement all convert here, through buffers sized once. Inputs are
/// checked (size, finiteness) before they are converted.
#[derive(Debug)]
pub struct CharacterIo {
    character: Character,
    io: PoseIo,
    /// Native model poses: the target, its previous frame, a step's output.
    target: Vec<f32>,
    target_prev: Vec<f32>,
    native_out: Vec<f32>,
}

impl CharacterIo {
    pub fn new(character: Character, io: PoseIo) -> CharacterIo {
        let n = character.pose_floats();
        CharacterIo {
            character,
            io,
            target: vec![0.0; n],
            target_prev: vec![0.0; n],
            native_out: vec![0.0; n],
        }
    }

    pub fn character(&self) -> &Character {
        &self.character
    }

    pub fn character_mut(&mut self) -> &mut Character {
        &mut self.character
    }

    pub fn io(&self) -> &PoseIo {
        &self.io
    }

    /// Floats of this character's poses in and out (the rig's when retargeted).
    pub fn pose_floats(&self) -> usize {
        self.io.pose_floats(self.character.pose_floats())
    }

    fn check_in(&self, what: &str, pose: &[f32]) -> Result<()> {
        check_len(what, pose, self.pose_floats())?;
        check_finite(what, pose)
    }

    /// [`Character::set_target`] with outside poses and an outside root velocity (engine units
    /// per second).
    pub fn set_target(
        &mut self,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<Vec3>,
        seconds: f32,
    ) -> Result<StepFlags> {
        self.check_in("target", target)?;
        if let Some(p) = target_prev {
            self.check_in("target_prev", p)?;
        }
        if let Some(v) = root_velocity {
            check_finite("root_velocity", &v.to_array())?;
        }
        let velocity = root_velocity.map(|v| self.io.vector_to_model(v).to_array());
        self.io.to_model(target, &mut self.target)?;
        if let Some(p) = target_prev {
            self.io.to_model(p, &mut self.target_prev)?;
        }
        let prev = target_prev.map(|_| &self.target_prev[..]);
        self.character
            .set_target(&self.target, prev, velocity, seconds)
    }

    /// [`Character::push_frame`] with an outside pose.
    pub fn push_frame(&mut self, pose: &[f32]) -> Result<()> {
        self.check_in("pose", pose)?;
        self.io.to_model(pose, &mut self.target)?;
        self.character.push_frame(&self.target)
    }

    /// Runs `step` (a step of the character into a native pose: [`Character::step`],
    /// [`Character::advance`]) and writes its pose into `out`, an outside pose. On error `out`
    /// is unchanged.
    pub fn step_with(
        &mut self,
        out: &mut [f32],
        step: impl FnOnce(&mut Character, &mut [f32]) -> Result<StepFlags>,
    ) -> Result<StepFlags> {
        check_len("pose_out", out, self.pose_floats())?;
        let flags = step(&mut self.character, &mut self.native_out)?;
        self.io.from_model(&self.native_out, out)?;
        Ok(flags)
    }

    /// [`Character::step`] into an outside pose.
    pub fn step(&mut self, out: &mut [f32]) -> Result<StepFlags> {
        self.step_with(out, Character::step)
    }

    /// A native pose of this character's model (a batch's output for it) into `out`, an outside
    /// pose.
    pub fn pose_from_model(&mut self, native: &[f32], out: &mut [f32]) -> Result<()> {
        self.io.from_model(native, out)
    }

    /// The newest pose ([`Character::current_pose`]) into `out`, an outside pose.
    pub fn current_pose(&mut self, out: &mut [f32]) -> Result<()> {
        check_len("pose_out", out, self.pose_floats())?;
        self.io.from_model(self.character.current_pose(), out)
    }

    /// The root's motion between the last two emitted poses, outside: the displacement (engine
    /// units) and the turn about the up axis.
    pub fn root_motion(&self) -> (Vec3, Quat) {
        let RootMotion {
            delta_pos,
            delta_yaw,
            ..
        } = self.character.root_motion();
        (
            self.io.vector_from_model(Vec3::from_array(delta_pos)),
            self.io
                .convention()
                .quat_to_engine(Quat::from_rotation_y(delta_yaw)),
        )
    }

    /// [`Character::place`] at an outside root position, facing the heading of an outside root
    /// rotation (its turn about the up axis; its length does not matter, but must not be zero).
    pub fn place(&mut self, position: Vec3, rotation: Quat) -> Result<()> {
        check_finite("root_position", &position.to_array())?;
        check_finite("root_rotation", &rotation.to_array())?;
        let len = rotation.length();
        if len < MIN_QUAT_NORM {
            return Err(Error::InvalidArgument(format!(
                "root_rotation is a zero quaternion (length {len:e})"
            )));
        }
        let conv = self.io.convention();
        let pos = conv.pos_from_engine(position) / self.io.scale();
        let front = conv.quat_from_engine(rotation.normalize()) * Vec3::Z;
        self.character.place(pos.to_array(), front.x.atan2(front.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::character::Start;
    use crate::model::{Model, test_fixture as model};
    use crate::retarget::{Reference, RetargetOptions, Rig};

    /// The model's own skeleton as a rig of `scale` times its size, rest rotations identity.
    fn own_rig(m: &Model, scale: f32) -> Arc<RetargetMap> {
        let s = &m.manifest().skeleton;
        let rot = vec![[0.0, 0.0, 0.0, 1.0]; s.joints.len()];
        let off: Vec<[f32; 3]> = s.offsets.iter().map(|o| o.map(|x| x * scale)).collect();
        let rig = Rig::new(&s.joints, &s.parents, &rot, &off, Convention::Native).unwrap();
        let opts = RetargetOptions {
            scale: Some(scale),
            reference: Reference::ModelRest,
            ..RetargetOptions::for_bundle(m.bundle())
        };
        Arc::new(RetargetMap::new(m.skeleton(), rig, &opts).unwrap())
    }

    fn walking(m: &Arc<Model>, seed: u64) -> Character {
        let mut c = Character::new(m.clone(), Start::Builtin("walk"), seed).unwrap();
        let mut t = c.current_pose().to_vec();
        t[2] += 1.0;
        c.set_target(&t, None, Some([0.0, 0.0, 0.8]), 0.7).unwrap();
        c
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn conventions_and_rigs_round_trip() {
        let m = model();
        let native = m.bundle().start_clip("walk").unwrap().1[..m.layout().pose].to_vec();
        for conv in Convention::ALL {
            for map in [None, Some(own_rig(&m, 1.3))] {
                let mut io = PoseIo::new(conv, map.clone());
                let n = io.pose_floats(native.len());
                assert_eq!(io.scale(), if map.is_some() { 1.3 } else { 1.0 });
                let (mut outside, mut back) = (vec![0.0; n], vec![0.0; native.len()]);
                io.from_model(&native, &mut outside).unwrap();
                io.to_model(&outside, &mut back).unwrap();
                assert!(max_diff(&native, &back) < 1e-5, "{conv:?}");
                if map.is_none() && conv != Convention::Unreal {
                    assert_eq!(native, back, "{conv:?}: a change of axes is exact");
                }
                let many = io
                    .many_to_model(&[outside.clone(), outside].concat(), 2, native.len())
                    .unwrap();
                assert_eq!(&many[..native.len()], &back[..]);
                assert_eq!(&many[native.len()..], &back[..]);
                assert!(io.to_model(&native[1..], &mut back).is_err());
                assert!(io.from_model(&native, &mut back[1..]).is_err());
            }
        }
    }

    /// A character in Unreal's convention on a rig 1.3 times the model's size moves as the same
    /// character in native, converted: poses, root motion, targets given with a velocity.
    #[test]
    fn a_converted_character_moves_as_the_native_one() {
        let m = model();
        let map = own_rig(&m, 1.3);
        let conv = Convention::Unreal;
        let mut io = PoseIo::new(conv, Some(map.clone()));
        let mut native = Character::new(m.clone(), Start::Builtin("walk"), 5).unwrap();
        let mut outside = CharacterIo::new(
            Character::new(m.clone(), Start::Builtin("walk"), 5).unwrap(),
            PoseIo::new(conv, Some(map)),
        );
        let (n, k) = (native.pose_floats(), outside.pose_floats());
        let mut target = native.current_pose().to_vec();
        target[2] += 1.5;
        let v = [0.0, 0.0, 0.5];
        native.set_target(&target, None, Some(v), 0.9).unwrap();
        let mut target_out = vec![0.0; k];
        io.from_model(&target, &mut target_out).unwrap();
        let v_out = io.vector_from_model(Vec3::from_array(v));
        outside
            .set_target(&target_out, None, Some(v_out), 0.9)
            .unwrap();
        let (mut a, mut b, mut a_out) = (vec![0.0; n], vec![0.0; k], vec![0.0; k]);
        for _ in 0..30 {
            let fa = native.step(&mut a).unwrap();
            assert_eq!(outside.step(&mut b).unwrap(), fa);
            io.from_model(&a, &mut a_out).unwrap();
            assert!(max_diff(&a_out, &b) < 1e-3, "{}", max_diff(&a_out, &b));
            let (dp, dr) = outside.root_motion();
            let m = native.root_motion();
            let want = io.vector_from_model(Vec3::from_array(m.delta_pos));
            assert!((dp - want).length() < 1e-3);
            let turn = conv.quat_to_engine(Quat::from_rotation_y(m.delta_yaw));
            assert!(dr.abs_diff_eq(turn, 1e-5));
        }
        outside.current_pose(&mut b).unwrap();
        io.from_model(native.current_pose(), &mut a_out).unwrap();
        assert!(max_diff(&a_out, &b) < 1e-3);
        // Bad input is an error that changes nothing.
        let blob = outside.character().save_state();
        let mut bad = b.clone();
        bad[3] = f32::NAN;
        assert!(outside.set_target(&bad, None, None, 1.0).is_err());
        assert!(outside.push_frame(&b[1..]).is_err());
        assert!(outside.step(&mut a_out[1..]).is_err());
        assert!(
            outside
                .place(Vec3::ZERO, Quat::from_xyzw(0.0, 0.0, 0.0, 0.0))
                .is_err()
        );
        assert_eq!(outside.character().save_state(), blob);
    }

    /// A pushed pose and a placement in Unity's convention land where the native ones do.
    #[test]
    fn pushed_frames_and_placement_convert() {
        let m = model();
        let conv = Convention::Unity;
        let mut io = PoseIo::new(conv, None);
        let mut native = walking(&m, 2);
        let mut outside = CharacterIo::new(walking(&m, 2), PoseIo::new(conv, None));
        let n = native.pose_floats();
        let mut pose = vec![0.0; n];
        io.from_model(native.current_pose(), &mut pose).unwrap();
        pose[0] += 0.25;
        outside.push_frame(&pose).unwrap();
        let mut back = vec![0.0; n];
        io.to_model(&pose, &mut back).unwrap();
        native.push_frame(&back).unwrap();
        assert_eq!(native.current_pose(), outside.character().current_pose());
        let (p, q) = (Vec3::new(1.0, 0.0, 2.0), Quat::from_rotation_y(0.6));
        outside.place(p, q).unwrap();
        let front = conv.quat_from_engine(q) * Vec3::Z;
        native
            .place(conv.pos_from_engine(p).to_array(), front.x.atan2(front.z))
            .unwrap();
        assert_eq!(native.current_pose(), outside.character().current_pose());
    }
}
