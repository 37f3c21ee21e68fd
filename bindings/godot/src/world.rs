//! The characters of a scene, advanced together by engine time (engine-free; `RsmtWorld` is the
//! Godot face of it).
//!
//! [`World::tick`] advances every character with [`rsmt::clock::advance_batch`], the clock of
//! [`Character::advance`] and of the C API's `rsmt_advance_batch`: the model frames that `dt`
//! makes due are stepped, and the pose shown is interpolated between the last two model frames
//! (positions lerp, rotations slerp), one model frame behind the newest. The characters due a
//! frame step together, one tract run per model and style length; with 60 engine frames a
//! second and a 30 fps model that is one batched run every other frame. The result equals
//! per-character `advance` within 1e-5 (tested below).
//!
//! Characters are addressed by [`CharacterId`], a generational index: an id stays invalid after
//! its character is removed, even when the slot is reused.
//!
//! Also here, for the Godot classes: the world's shared default model
//! ([`World::default_model`]), the once-per-frame gate of its tick ([`FrameGate`]) and the
//! main-thread rule ([`require_main_thread`]).

use std::sync::Arc;

use rsmt::batch::BatchScratch;
use rsmt::character::{Character, RootMotion, StepFlags};
use rsmt::clock::{ClockScratch, advance_batch, check_dt};
use rsmt::error::{Error, Result};
use rsmt::job::BatchJob;
use rsmt::model::Model;

/// A character's id in a [`World`]: slot index and the slot's generation at insertion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CharacterId {
    index: u32,
    generation: u32,
}

impl CharacterId {
    /// Packs the id into one non-zero integer (for Godot, which stores it as an `int`).
    pub fn to_bits(self) -> i64 {
        ((self.generation as i64) << 32) | self.index as i64
    }
    /// The inverse of [`CharacterId::to_bits`]; `None` for values no id packs to.
    pub fn from_bits(bits: i64) -> Option<CharacterId> {
        let generation = (bits >> 32) as u32;
        (bits >= 0 && generation != 0).then_some(CharacterId {
            index: bits as u32,
            generation,
        })
    }
}

#[derive(Debug)]
struct Slot {
    generation: u32,
    entry: Option<Entry>,
}

#[derive(Debug)]
struct Entry {
    /// The character; `None` only while a parallel tick's job holds it.
    ch: Option<Character>,
    /// The pose shown after the last tick (native convention, metres).
    shown: Vec<f32>,
    /// Flags of the last tick.
    flags: StepFlags,
}

impl Entry {
    fn ch(&self) -> &Character {
        self.ch
            .as_ref()
            .expect("a parallel tick hands every character back")
    }
    fn ch_mut(&mut self) -> &mut Character {
        self.ch
            .as_mut()
            .expect("a parallel tick hands every character back")
    }
}

/// Characters advanced together (see the module docs).
#[derive(Debug, Default)]
pub struct World {
    slots: Vec<Slot>,
    free: Vec<u32>,
    scratch: BatchScratch,
    clocks: ClockScratch,
    /// The batch job of [`World::tick_with`], shared with the worker threads that run its parts.
    job: Arc<BatchJob<Character>>,
    /// The slot of each character of a parallel tick, in the order the job took them.
    ticked: Vec<usize>,
    /// Per-tick buffers, reused: the poses and flags of the batch.
    outs: Vec<f32>,
    flags: Vec<StepFlags>,
    /// The model of characters that name none, loaded once for the whole world.
    default_model: Option<Arc<Model>>,
}

impl World {
    pub fn new() -> World {
        World::default()
    }

    /// Number of characters.
    pub fn len(&self) -> usize {
        self.slots.iter().filter(|s| s.entry.is_some()).count()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The world's default model (for characters that set none): `load`ed on the first call,
    /// the same `Arc` afterwards. A failed load is returned and tried again on the next call.
    pub fn default_model(&mut self, load: impl FnOnce() -> Result<Model>) -> Result<Arc<Model>> {
        if let Some(m) = &self.default_model {
            return Ok(Arc::clone(m));
        }
        let m = Arc::new(load()?);
        self.default_model = Some(Arc::clone(&m));
        Ok(m)
    }

    /// Adds a character; it shows its newest history pose until the first tick.
    pub fn add(&mut self, ch: Character) -> CharacterId {
        let entry = Entry {
            shown: ch.current_pose().to_vec(),
            flags: ch.flags(),
            ch: Some(ch),
        };
        let index = match self.free.pop() {
            Some(i) => i,
            None => {
                self.slots.push(Slot {
                    generation: 0,
                    entry: None,
                });
                (self.slots.len() - 1) as u32
            }
        };
        let slot = &mut self.slots[index as usize];
        // Generations start at 1 so that no id packs to 0; they wrap past u32::MAX to 1.
        slot.generation = slot.generation.checked_add(1).unwrap_or(1);
        slot.entry = Some(entry);
        CharacterId {
            index,
            generation: slot.generation,
        }
    }

    /// Removes a character and returns it; `None` for a stale or unknown id.
    pub fn remove(&mut self, id: CharacterId) -> Option<Character> {
        let slot = self.slots.get_mut(id.index as usize)?;
        if slot.generation != id.generation {
            return None;
        }
        let e = slot.entry.take()?;
        self.free.push(id.index);
        e.ch
    }

    fn entry(&self, id: CharacterId) -> Result<&Entry> {
        self.slots
            .get(id.index as usize)
            .filter(|s| s.generation == id.generation)
            .and_then(|s| s.entry.as_ref())
            .ok_or_else(|| stale(id))
    }
    fn entry_mut(&mut self, id: CharacterId) -> Result<&mut Entry> {
        self.slots
            .get_mut(id.index as usize)
            .filter(|s| s.generation == id.generation)
            .and_then(|s| s.entry.as_mut())
            .ok_or_else(|| stale(id))
    }

    /// The character, for reading its model, style and state.
    pub fn character(&self, id: CharacterId) -> Result<&Character> {
        Ok(self.entry(id)?.ch())
    }

    /// Plans a transition, as [`Character::set_target`] (same arguments and errors).
    pub fn set_target(
        &mut self,
        id: CharacterId,
        target: &[f32],
        target_prev: Option<&[f32]>,
        root_velocity: Option<[f32; 3]>,
        seconds: f32,
    ) -> Result<StepFlags> {
        self.entry_mut(id)?
            .ch_mut()
            .set_target(target, target_prev, root_velocity, seconds)
    }

    /// Attaches a style (see [`Character::set_style`]).
    pub fn set_style(&mut self, id: CharacterId, style: Arc<rsmt::style::Style>) -> Result<()> {
        self.entry_mut(id)?.ch_mut().set_style(style)
    }

    /// Scales the noise of the next targets (see [`Character::set_noise_scale`]).
    pub fn set_noise_scale(&mut self, id: CharacterId, scale: f32) -> Result<()> {
        self.entry_mut(id)?.ch_mut().set_noise_scale(scale)
    }

    /// Appends a frame the engine animated (see [`Character::push_frame`]): it is shown at once,
    /// any transition ends, and the clock restarts from it.
    pub fn push_frame(&mut self, id: CharacterId, pose: &[f32]) -> Result<()> {
        let e = self.entry_mut(id)?;
        e.ch_mut().push_frame(pose)?;
        e.shown.copy_from_slice(pose);
        e.flags = StepFlags::HOLDING;
        Ok(())
    }

    /// The pose shown after the last tick: `10 + 4·J` floats, native convention, metres.
    pub fn pose(&self, id: CharacterId) -> Result<&[f32]> {
        Ok(&self.entry(id)?.shown)
    }
    /// Flags of the last tick: the union of the steps taken, or the current status when none
    /// was due (as [`Character::advance`]).
    pub fn flags(&self, id: CharacterId) -> Result<StepFlags> {
        Ok(self.entry(id)?.flags)
    }
    /// The root's motion between the poses shown after the last two ticks.
    pub fn root_motion(&self, id: CharacterId) -> Result<RootMotion> {
        Ok(self.entry(id)?.ch().root_motion())
    }

    /// Advances every character by `dt_seconds` of engine time (see the module docs). At most
    /// one second of model frames is stepped per character; a longer gap is dropped. A bad `dt`
    /// is an error that changes nothing. When a batched run fails, the characters in it keep
    /// the pose shown, their flags read [`StepFlags::NONE`], the others advance, and the error
    /// is returned; a failure in a character's first model frame of the tick leaves it as it
    /// was, one in a later frame keeps the frames stepped before it.
    pub fn tick(&mut self, dt_seconds: f32) -> Result<()> {
        check_dt(dt_seconds)?;
        let entries = || self.slots.iter().filter_map(|s| s.entry.as_ref());
        let stride = entries().map(|e| e.ch().pose_floats()).max().unwrap_or(0);
        let n = entries().count();
        self.outs.resize(n * stride, 0.0);
        self.flags.clear();
        self.flags.resize(n, StepFlags::NONE);
        let mut chars: Vec<&mut Character> = self
            .slots
            .iter_mut()
            .filter_map(|s| s.entry.as_mut().map(Entry::ch_mut))
            .collect();
        let r = advance_batch(
            &mut self.scratch,
            &mut self.clocks,
            &mut chars,
            dt_seconds,
            &mut self.outs,
            stride,
            &mut self.flags,
        );
        drop(chars);
        let entries = self.slots.iter_mut().filter_map(|s| s.entry.as_mut());
        for (k, e) in entries.enumerate() {
            e.flags = self.flags[k];
            if e.flags != StepFlags::NONE {
                let m = e.shown.len();
                e.shown
                    .copy_from_slice(&self.outs[k * stride..k * stride + m]);
            }
        }
        r
    }
}

impl World {
    /// [`World::tick`] with the batch in parts on the engine's worker threads: the world's batch
    /// job ([`rsmt::job`]) takes the characters, `dispatch(parts, job)` must call
    /// `job.run_part(i)` for every `i` in `0..parts`, on any threads, and return when all have
    /// returned (`RsmtWorld` adds a `WorkerThreadPool` group task and waits for it), then the
    /// characters come back. The poses and flags are [`World::tick`]'s, to the bit; a part the
    /// dispatch did not run is run here. Errors as `tick`.
    pub fn tick_with(
        &mut self,
        dt_seconds: f32,
        dispatch: impl FnOnce(usize, &Arc<BatchJob<Character>>),
    ) -> Result<()> {
        check_dt(dt_seconds)?;
        let stride = self
            .slots
            .iter()
            .filter_map(|s| s.entry.as_ref())
            .map(|e| e.ch().pose_floats())
            .max()
            .unwrap_or(0);
        self.ticked.clear();
        let ticked = &mut self.ticked;
        let items = self.slots.iter_mut().enumerate().filter_map(|(k, s)| {
            let e = s.entry.as_mut()?;
            ticked.push(k);
            e.ch.take().map(|c| (ticked.len() - 1, c))
        });
        let parts = self.job.prepare_advance(items, dt_seconds, stride)?;
        dispatch(parts, &self.job);
        self.job.run_remaining()?;
        let mut first_err = None;
        let (slots, ticked) = (&mut self.slots, &self.ticked);
        self.job.finish(|k, ch, r| {
            let Some(e) = slots[ticked[k]].entry.as_mut() else {
                return;
            };
            match r {
                Ok((pose, flags)) => {
                    e.shown.copy_from_slice(pose);
                    e.flags = flags;
                }
                Err(err) => {
                    e.flags = StepFlags::NONE;
                    first_err.get_or_insert(err);
                }
            }
            e.ch = Some(ch);
        })?;
        first_err.map_or(Ok(()), Err)
    }
}

fn stale(id: CharacterId) -> Error {
    Error::InvalidArgument(format!(
        "no character {} (generation {}) in this world: removed or never added",
        id.index, id.generation
    ))
}

/// Lets the world tick once per engine frame, whichever character's modifier runs first in it.
/// A frame is its number and whether it is a physics frame (a skeleton whose modifiers run in
/// physics processing), so physics frames without a process frame, and several in one, tick
/// too. Characters of one world should share one callback mode: each mode ticks the world by
/// its own deltas.
#[derive(Clone, Copy, Debug, Default)]
pub struct FrameGate {
    last: Option<(bool, u64)>,
}

impl FrameGate {
    /// True the first time it is asked about this frame.
    pub fn first(&mut self, physics: bool, frame: u64) -> bool {
        let key = (physics, frame);
        if self.last == Some(key) {
            return false;
        }
        self.last = Some(key);
        true
    }
}

/// The world and every character live on the main thread: Godot objects of this extension are
/// not shared between threads (godot-rust without `experimental-threads`), and every character
/// borrows the one world. An error, naming `what()`, unless `is_main`.
pub fn require_main_thread(is_main: bool, what: impl FnOnce() -> String) -> Result<()> {
    if is_main {
        return Ok(());
    }
    Err(Error::InvalidArgument(format!(
        "{} ran off the main thread (a node with process_thread_group = Sub Thread, or a \
         thread of your own); rsmt's characters share one world and run on the main thread only: \
         set process_thread_group to Main Thread (or Inherit under a main-thread parent)",
        what()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::tiny;
    use glam::{Quat, Vec3};
    use rsmt::character::Start;

    /// A target `metres` ahead of the character's newest pose, turned by `yaw`.
    fn target_ahead(ch: &Character, metres: f32, yaw: f32) -> Vec<f32> {
        let mut t = ch.current_pose().to_vec();
        let (p, q) = (
            Vec3::from_slice(&t[0..3]),
            Quat::from_slice(&t[3..7]).normalize(),
        );
        let front = q * Vec3::Z;
        let p = p + front * metres;
        let q = Quat::from_rotation_y(yaw) * q;
        t[0..3].copy_from_slice(&p.to_array());
        t[3..7].copy_from_slice(&q.to_array());
        t
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// 80 characters (every seventh holding, re-targets mid-way) ticked by `tick_with` with the
    /// parts on std threads, in the order a pool takes them, against a twin world ticked by
    /// `tick`: the same poses and flags to the bit, frame after frame.
    #[test]
    fn tick_with_parts_on_threads_shows_the_bits_of_tick() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let model = tiny();
        let (mut serial, mut parallel) = (World::new(), World::new());
        let mut ids = Vec::new();
        for seed in 0..80u64 {
            let a =
                serial.add(Character::new(model.clone(), Start::Builtin("walk"), seed).unwrap());
            let b =
                parallel.add(Character::new(model.clone(), Start::Builtin("walk"), seed).unwrap());
            ids.push((a, b));
        }
        let dts = [1.0 / 30.0, 1.0 / 60.0, 0.05, 1.0 / 144.0];
        let mut most = 0;
        for frame in 0..14 {
            if frame % 6 == 1 {
                for (k, &(a, b)) in ids.iter().enumerate().filter(|(k, _)| k % 7 != 6) {
                    let t = target_ahead(serial.character(a).unwrap(), 1.0 + 0.01 * k as f32, 0.3);
                    serial.set_target(a, &t, None, None, 1.1).unwrap();
                    parallel.set_target(b, &t, None, None, 1.1).unwrap();
                }
            }
            let dt = dts[frame % dts.len()];
            serial.tick(dt).unwrap();
            parallel
                .tick_with(dt, |parts, job| {
                    most = most.max(parts);
                    let next = AtomicUsize::new(0);
                    std::thread::scope(|s| {
                        for _ in 0..3 {
                            s.spawn(|| {
                                loop {
                                    let i = next.fetch_add(1, Ordering::Relaxed);
                                    if i >= parts {
                                        break;
                                    }
                                    job.run_part(i).unwrap();
                                }
                            });
                        }
                    });
                })
                .unwrap();
            for &(a, b) in &ids {
                let bits = |w: &World, id| -> Vec<u32> {
                    w.pose(id).unwrap().iter().map(|x| x.to_bits()).collect()
                };
                assert_eq!(bits(&serial, a), bits(&parallel, b), "frame {frame}");
                assert_eq!(serial.flags(a).unwrap(), parallel.flags(b).unwrap());
            }
        }
        assert!(most >= 2, "{most} parts at most");
        // Every character is back: the world's calls work on each.
        for &(_, b) in &ids {
            parallel.character(b).unwrap();
        }
    }

    /// Three characters with their own seeds and targets, ticked by an uneven engine clock,
    /// show what `Character::advance` shows for each alone.
    #[test]
    fn tick_matches_per_character_advance() {
        let model = tiny();
        let mut world = World::new();
        let mut alone = Vec::new();
        let mut ids = Vec::new();
        for (seed, metres, yaw, seconds) in
            [(1, 1.5, 0.0, 1.0), (2, 2.0, 1.0, 1.6), (3, 0.8, -2.0, 0.7)]
        {
            let mut a = Character::new(model.clone(), Start::Builtin("walk"), seed).unwrap();
            let b = Character::new(model.clone(), Start::Builtin("walk"), seed).unwrap();
            let t = target_ahead(&a, metres, yaw);
            a.set_target(&t, None, None, seconds).unwrap();
            let id = world.add(b);
            world.set_target(id, &t, None, None, seconds).unwrap();
            ids.push(id);
            alone.push(a);
        }
        let n = model.manifest().pose_floats();
        let mut out = vec![0.0; n];
        let dts = [
            1.0 / 60.0,
            1.0 / 60.0,
            1.0 / 30.0,
            0.05,
            0.0,
            1.0 / 144.0,
            0.1,
        ];
        let mut arrived = [false; 3];
        for frame in 0..150 {
            let dt = dts[frame % dts.len()];
            world.tick(dt).unwrap();
            for (k, (id, a)) in ids.iter().zip(alone.iter_mut()).enumerate() {
                let f = a.advance(dt, &mut out).unwrap();
                let d = max_diff(world.pose(*id).unwrap(), &out);
                assert!(d <= 1e-5, "frame {frame}, character {k}: differs by {d}");
                assert_eq!(world.flags(*id).unwrap(), f, "frame {frame}, character {k}");
                let (m, r) = (world.root_motion(*id).unwrap(), a.root_motion());
                for i in 0..3 {
                    assert!(
                        (m.delta_pos[i] - r.delta_pos[i]).abs() <= 1e-5,
                        "{m:?} vs {r:?}"
                    );
                    assert!(
                        (m.delta_pos_local[i] - r.delta_pos_local[i]).abs() <= 1e-5,
                        "{m:?} vs {r:?}"
                    );
                }
                assert!((m.delta_yaw - r.delta_yaw).abs() <= 1e-5, "{m:?} vs {r:?}");
                arrived[k] |= f.contains(StepFlags::ARRIVED);
            }
        }
        assert_eq!(arrived, [true; 3], "every character reached its target");
    }

    /// A 60 Hz engine clock on a 30 fps model: one batched step every other tick, and a long
    /// hitch steps at most a second of model frames.
    #[test]
    fn steps_follow_the_engine_clock() {
        let model = tiny();
        let fps = model.manifest().fps;
        let mut world = World::new();
        let mut ch = Character::new(model.clone(), Start::Builtin("walk"), 7).unwrap();
        let t = target_ahead(&ch, 30.0, 0.0);
        ch.set_target(&t, None, None, 80.0 / fps).unwrap();
        let id = world.add(ch);
        let frames_left = |w: &World| w.character(id).unwrap().frames_left();
        let start = frames_left(&world);
        for _ in 0..10 {
            world.tick(0.5 / fps).unwrap();
        }
        // The first step of a plan resolves it (frames_left counts the plan until then).
        assert_eq!(
            start - frames_left(&world),
            5,
            "ten half-frame ticks make five steps"
        );
        let before = frames_left(&world);
        world.tick(10.0).unwrap();
        let taken = before - frames_left(&world);
        assert_eq!(
            taken as f32,
            fps.ceil(),
            "a 10 s hitch steps one second of frames"
        );
        let before = frames_left(&world);
        world.tick(0.0).unwrap();
        assert_eq!(frames_left(&world), before, "dt = 0 steps nothing");
        assert!(world.flags(id).unwrap().contains(StepFlags::IN_TRANSITION));
    }

    #[test]
    fn ids_go_stale_when_removed() {
        let model = tiny();
        let mut world = World::new();
        let a = world.add(Character::new(model.clone(), Start::Builtin("walk"), 1).unwrap());
        assert_eq!(world.len(), 1);
        assert_eq!(CharacterId::from_bits(a.to_bits()), Some(a));
        assert!(world.remove(a).is_some());
        assert!(world.remove(a).is_none(), "removing twice");
        let b = world.add(Character::new(model.clone(), Start::Builtin("walk"), 2).unwrap());
        assert_eq!(b.index, a.index, "the slot is reused");
        assert_ne!(b, a);
        let err = world.pose(a).unwrap_err().to_string();
        assert!(err.contains("no character"), "{err}");
        assert!(world.set_target(a, &[0.0; 3], None, None, 1.0).is_err());
        assert!(world.pose(b).is_ok());
        assert_eq!(CharacterId::from_bits(0), None);
        assert_eq!(CharacterId::from_bits(-5), None);
        assert_eq!(
            CharacterId::from_bits(7),
            None,
            "generation 0 is never issued"
        );
    }

    /// Bad input is refused and changes nothing.
    #[test]
    fn bad_input_changes_nothing() {
        let model = tiny();
        let mut world = World::new();
        let id = world.add(Character::new(model.clone(), Start::Builtin("walk"), 1).unwrap());
        world.tick(0.1).unwrap();
        let shown = world.pose(id).unwrap().to_vec();
        assert!(world.tick(f32::NAN).is_err());
        assert!(world.tick(-0.1).is_err());
        let n = shown.len();
        let mut bad = shown.clone();
        bad[12] = f32::INFINITY;
        assert!(world.set_target(id, &bad, None, None, 1.0).is_err());
        assert!(
            world
                .set_target(id, &shown[..n - 1], None, None, 1.0)
                .is_err()
        );
        assert!(world.set_target(id, &shown, None, None, 0.0).is_err());
        assert!(world.push_frame(id, &bad).is_err());
        assert!(world.set_noise_scale(id, -1.0).is_err());
        assert_eq!(world.pose(id).unwrap(), &shown[..]);
        assert!(!world.character(id).unwrap().is_in_transition());
        // A pushed frame shows at once and restarts the clock from it.
        let mut pushed = shown.clone();
        pushed[0] += 0.25;
        world.push_frame(id, &pushed).unwrap();
        assert_eq!(world.pose(id).unwrap(), &pushed[..]);
        world.tick(0.0).unwrap();
        assert!(max_diff(world.pose(id).unwrap(), &pushed) <= 1e-6);
        assert_eq!(world.flags(id).unwrap(), StepFlags::HOLDING);
    }

    #[test]
    fn one_default_model_per_world() {
        let mut world = World::new();
        let loads = std::cell::Cell::new(0);
        let load = || {
            loads.set(loads.get() + 1);
            Model::from_file(crate::test_support::repo("tests/fixtures/tiny.rsmt"))
        };
        let a = world.default_model(load).unwrap();
        let b = world.default_model(load).unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(loads.get(), 1, "loaded once");
        let mut other = World::new();
        let failed = other.default_model(|| Err(Error::Io("no bundle".into())));
        assert!(failed.is_err());
        let c = other.default_model(load).unwrap();
        assert!(!Arc::ptr_eq(&a, &c), "each world has its own");
        assert_eq!(loads.get(), 2, "a failed load is tried again");
    }

    #[test]
    fn frame_gate_ticks_once_per_frame() {
        let mut g = FrameGate::default();
        assert!(g.first(false, 10));
        assert!(!g.first(false, 10), "the second character of a frame");
        assert!(g.first(false, 11));
        assert!(g.first(true, 11), "a physics frame is another frame");
        assert!(g.first(true, 12), "two physics frames in one process frame");
        assert!(!g.first(true, 12));
    }

    #[test]
    fn main_thread_only() {
        assert!(require_main_thread(true, || unreachable!()).is_ok());
        let e = require_main_thread(false, || "RsmtCharacter Bob".into())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("RsmtCharacter Bob") && e.contains("process_thread_group"),
            "{e}"
        );
    }
}
