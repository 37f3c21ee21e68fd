//! The character part of the C API: create, drive (style, target, phase, pushed frames), step
//! one or many, root motion, save and restore, destroy.
//!
//! Every pose in and out is in the character's coordinate convention and layout, converted by
//! the core (`src/pose_io.rs`); the core works in native. Arguments are checked (NULL, size,
//! finiteness) on the caller's values first, so a steady-state step, push or target allocates
//! nothing here.

use std::ffi::{c_char, c_void};
use std::sync::Arc;

use glam::{Quat, Vec3};

use super::abi::{convention, pose_arg, pose_out_arg, poses_in};
use super::handles::{Guarded, GuardedLock, HandleKind, Registry};
use super::model::get_model;
use super::panic::ffi_boundary;
use super::pool::{BatchCtx, recycle, release_batch_engines, with_batch_ctx};
use super::ptr::{self, opt_out, read_struct, write_default};
use super::retarget::retarget_for;
use super::status::RsmtStatus;
use super::style::{RsmtClipView, clip_in, get_style};
use super::{RsmtCharacter, RsmtModel, RsmtRetarget, RsmtStyle};
use crate::batch::{BatchScratch, prepare_batch, step_batch};
use crate::character::{Character, Start, StepFlags};
use crate::clock::ClockScratch;
use crate::convention::Convention;
use crate::error::{Error, Result, check_finite};
use crate::pose_io::{CharacterIo, PoseIo};

/// Step flag: the frame is part of a transition that has not reached its last frame.
pub const RSMT_FLAG_IN_TRANSITION: u32 = 1;
/// Step flag: the frame is the transition's last one: the network's attempt at the target, on
/// time. It does not promise the pose equals the target; `rsmt_get_arrival` gives how far it is.
pub const RSMT_FLAG_ARRIVED: u32 = 2;
/// Step flag: the requested duration was outside the model's range and was clamped.
pub const RSMT_FLAG_CLAMPED: u32 = 4;
/// Step flag: no transition; the character holds its last frame.
pub const RSMT_FLAG_HOLDING: u32 = 8;
/// Step flag: some joint's rotation in this pose is farther from the rotations the model was
/// trained on than any training frame, by over 15 degrees: the pose may be broken (a knee bent
/// backwards, the head turned round); a game may fall back to its own animation. Only models
/// whose bundle records the training range raise it (`rsmt_model_info.has_pose_range`).
pub const RSMT_FLAG_OUT_OF_RANGE: u32 = 16;

const _: () = {
    assert!(RSMT_FLAG_IN_TRANSITION == StepFlags::IN_TRANSITION.0);
    assert!(RSMT_FLAG_ARRIVED == StepFlags::ARRIVED.0);
    assert!(RSMT_FLAG_CLAMPED == StepFlags::CLAMPED.0);
    assert!(RSMT_FLAG_HOLDING == StepFlags::HOLDING.0);
    assert!(RSMT_FLAG_OUT_OF_RANGE == StepFlags::OUT_OF_RANGE.0);
};

/// Coordinate convention: right-handed, +Y up, +Z the character's front, +X its left, metres.
pub const RSMT_CONVENTION_NATIVE: u32 = 0;
/// Coordinate convention: Unity. Left-handed, +Y up, +Z front, +X right, metres.
pub const RSMT_CONVENTION_UNITY: u32 = 1;
/// Coordinate convention: Unreal, in actor space. Left-handed, +Z up, +X front, +Y right,
/// centimetres.
pub const RSMT_CONVENTION_UNREAL: u32 = 2;
/// Coordinate convention: Godot. The native axes and units (Godot's model front is +Z).
pub const RSMT_CONVENTION_GODOT: u32 = 3;

const _: () = {
    assert!(RSMT_CONVENTION_NATIVE == Convention::Native as u32);
    assert!(RSMT_CONVENTION_UNITY == Convention::Unity as u32);
    assert!(RSMT_CONVENTION_UNREAL == Convention::Unreal as u32);
    assert!(RSMT_CONVENTION_GODOT == Convention::Godot as u32);
};

/// `rsmt_target_desc.flags`: derive the target's motion from `root_velocity` (the frame before
/// the target is the target moved back by `root_velocity / fps`). `target_prev` must be NULL.
pub const RSMT_TARGET_USE_ROOT_VELOCITY: u32 = 1;

/// How to create a character (`rsmt_create_character`). Set `struct_size`, call
/// `rsmt_character_desc_default`, then change what you need. Nothing in it is kept after the
/// call: names and poses are copied.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct RsmtCharacterDesc {
    /// In: `sizeof(rsmt_character_desc)`.
    pub struct_size: u32,
    /// Convention of every pose in and out of this character (`history` here, and every later
    /// call): one of `RSMT_CONVENTION_*`. Default: `RSMT_CONVENTION_NATIVE`.
    pub convention: u32,
    /// Start from this built-in start clip (NUL-terminated UTF-8; `rsmt_get_model_start_name`
    /// lists them), or NULL. At most one of `start_name` and `history` may be set; with
    /// neither, the character starts on the model's first built-in start clip. Default NULL.
    pub start_name: *const c_char,
    /// Or start from these poses: `history_frames * pose_floats` floats, frame-major, oldest
    /// first, in `convention`; the last 10 are used. Default NULL.
    pub history: *const f32,
    /// Poses in `history`: at least 10 (`rsmt_model_info.min_start_frames`); must be 0 when
    /// `history` is NULL. Default 0.
    pub history_frames: u32,
    /// Floats per pose of `history`: must equal `rsmt_model_info.pose_floats` when `history`
    /// is set; ignored otherwise. Default 0.
    pub pose_floats: u32,
    /// Seed of the character's noise stream: the same seed and calls give the same motion.
    /// Default 0.
    pub seed: u64,
    /// The style to start with, a style of the same model; 0 (the default) picks the model's
    /// first built-in style. The character holds its own reference: the handle may be
    /// destroyed after the call.
    pub style: RsmtStyle,
    /// Scales the noise of every transition: 0 gives the most likely motion (deterministic,
    /// whatever the seed), 1 (the default) the trained distribution. Finite and >= 0.
    pub noise_scale: f32,
    /// A retarget map of the same model (`rsmt_create_retarget`), or 0 (the default) for the
    /// model's own joints. With one, every pose in and out of this character (`history`,
    /// targets, pushed frames, steps) is a rig pose of `rsmt_retarget_info.pose_floats` floats
    /// (in `convention`), and root motion and target velocities are in the rig's scale. The
    /// character holds its own reference: the handle may be destroyed after the call. (ABI 1.1)
    pub retarget: RsmtRetarget,
}

impl Default for RsmtCharacterDesc {
    fn default() -> RsmtCharacterDesc {
        RsmtCharacterDesc {
            struct_size: std::mem::size_of::<RsmtCharacterDesc>() as u32,
            convention: RSMT_CONVENTION_NATIVE,
            start_name: std::ptr::null(),
            history: std::ptr::null(),
            history_frames: 0,
            pose_floats: 0,
            seed: 0,
            style: 0,
            noise_scale: 1.0,
            retarget: 0,
        }
    }
}

/// A transition request (`rsmt_set_target`). Set `struct_size`, call `rsmt_target_desc_default`,
/// then fill in the target. Nothing in it is kept after the call: the poses are copied.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct RsmtTargetDesc {
    /// In: `sizeof(rsmt_target_desc)`.
    pub struct_size: u32,
    /// `RSMT_TARGET_*` bits; other bits are an error. Default 0.
    pub flags: u32,
    /// Floats per pose of `target` and `target_prev`: must equal `rsmt_model_info.pose_floats`.
    /// Default 0 (so it must be set).
    pub pose_floats: u32,
    /// Duration of the transition, seconds: rounded to model frames and clamped to the
    /// model's range (the steps then carry `RSMT_FLAG_CLAMPED`). Zero or negative is
    /// `RSMT_STATUS_INVALID_ARGUMENT`, NaN or infinite `RSMT_STATUS_NOT_FINITE`. Default 1.
    pub seconds: f32,
    /// The pose to arrive at, in the character's convention; never NULL.
    pub target: *const f32,
    /// The pose one model frame before the target (gives the target's motion), or NULL: then
    /// `root_velocity` when `RSMT_TARGET_USE_ROOT_VELOCITY` is set, else a still target.
    /// Default NULL.
    pub target_prev: *const f32,
    /// Root velocity at the target, in the character's convention, engine units per second
    /// (m/s; cm/s for Unreal). Read only with `RSMT_TARGET_USE_ROOT_VELOCITY`. Default 0.
    pub root_velocity: [f32; 3],
}

impl Default for RsmtTargetDesc {
    fn default() -> RsmtTargetDesc {
        RsmtTargetDesc {
            struct_size: std::mem::size_of::<RsmtTargetDesc>() as u32,
            flags: 0,
            pose_floats: 0,
            seconds: 1.0,
            target: std::ptr::null(),
            target_prev: std::ptr::null(),
            root_velocity: [0.0; 3],
        }
    }
}

/// `rsmt_character_desc` of ABI 1.0 ended before `retarget`.
const CHARACTER_DESC_V1_SIZE: usize = std::mem::offset_of!(RsmtCharacterDesc, retarget);
const TARGET_DESC_V1_SIZE: usize = std::mem::size_of::<RsmtTargetDesc>();

/// Every live character.
pub static CHARACTERS: Registry<Guarded<CharacterIo>> = Registry::new(HandleKind::Character);

/// Runs `f` on the character behind `h`, locked without waiting (`RSMT_STATUS_BUSY` if another
/// thread is using it).
pub fn with_character<R>(
    h: RsmtCharacter,
    f: impl FnOnce(&mut CharacterIo) -> Result<R>,
) -> Result<R> {
    let g = CHARACTERS.get(h)?;
    let mut lock = g.try_lock()?;
    f(&mut lock)
}

/// Fills `*desc` with the defaults listed at each field of `rsmt_character_desc`. Set
/// `desc->struct_size = sizeof(rsmt_character_desc)` first (it is kept); at most that many bytes
/// are written. `RSMT_STATUS_NULL_ARGUMENT` if `desc` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing
/// written) for a bad `struct_size`.
///
/// # Safety
/// `desc` must point to a writable `rsmt_character_desc` of `desc->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_character_desc_default(desc: *mut RsmtCharacterDesc) -> RsmtStatus {
    ffi_boundary!({
        unsafe {
            write_default(
                desc,
                CHARACTER_DESC_V1_SIZE,
                RsmtCharacterDesc::default(),
                "desc",
            )
        }
    })
}

/// Creates a character of `model` at rest on its start (see `rsmt_character_desc`) and returns
/// its handle in `*out`. Takes well under a millisecond; the first step of a transition runs
/// the warm-up. The character holds its own reference to the model and style: their handles
/// may be destroyed while it lives. Destroy it with `rsmt_destroy_character` (or
/// `rsmt_destroy_all`).
///
/// Errors: `RSMT_STATUS_NULL_ARGUMENT` (`desc` or `out` NULL, `history` NULL with
/// `history_frames > 0`), `RSMT_STATUS_WRONG_SIZE` (`struct_size`, `pose_floats` not the model's,
/// fewer than 10 history poses), `RSMT_STATUS_INVALID_ARGUMENT` (both `start_name` and `history`
/// set, an unknown start name, an unknown convention, a negative `noise_scale`, a style of
/// another model), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite history value or noise scale),
/// the handle statuses for `model` and `desc->style`. `*out` is unchanged on error.
///
/// # Safety
/// `desc` must point to a readable `rsmt_character_desc` whose pointers follow its field
/// docs; `out` to a writable `rsmt_character`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_create_character(
    model: RsmtModel,
    desc: *const RsmtCharacterDesc,
    out: *mut RsmtCharacter,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(out, "out")?;
        let d = unsafe { read_struct(desc, CHARACTER_DESC_V1_SIZE, "desc") }?;
        let conv = convention(d.convention, "desc->convention")?;
        if !d.noise_scale.is_finite() {
            return Err(Error::NotFinite(format!(
                "desc->noise_scale = {}",
                d.noise_scale
            )));
        }
        let m = get_model(model)?;
        let rt = retarget_for(d.retarget, &m, "desc->retarget")?;
        let mut io = PoseIo::new(conv, rt);
        let style = match d.style {
            0 => None,
            h => {
                let s = get_style(h).map_err(|e| e.context("desc->style"))?;
                if !s.is_for(&m) {
                    return Err(Error::InvalidArgument(
                        "desc->style was made for another model".into(),
                    ));
                }
                Some(s)
            }
        };
        let n = m.manifest().pose_floats();
        let history;
        let start = match (d.start_name.is_null(), d.history.is_null()) {
            (false, false) => {
                return Err(Error::InvalidArgument(
                    "desc: set start_name or history, not both".into(),
                ));
            }
            (false, true) => {
                if d.history_frames != 0 {
                    return Err(Error::InvalidArgument(
                        "desc: history_frames must be 0 with a start_name".into(),
                    ));
                }
                Start::Builtin(unsafe { ptr::in_str(d.start_name, "desc->start_name") }?)
            }
            (true, false) => {
                let frames = d.history_frames as usize;
                if frames < crate::bundle::MIN_CONTEXT_FRAMES {
                    return Err(Error::WrongSize(format!(
                        "desc->history_frames = {frames}: a start history needs at least {} poses",
                        crate::bundle::MIN_CONTEXT_FRAMES
                    )));
                }
                let raw = unsafe {
                    poses_in(
                        d.history,
                        frames,
                        d.pose_floats as usize,
                        io.pose_floats(n),
                        "desc->history",
                    )
                }?;
                history = io.many_to_model(&raw, frames, n)?;
                Start::History(&history)
            }
            (true, true) => {
                if d.history_frames != 0 {
                    return Err(Error::NullArgument("desc->history".into()));
                }
                let first = m.manifest().starts.first().ok_or_else(|| {
                    Error::InvalidArgument(
                        "this model has no built-in start clip: give desc->history".into(),
                    )
                })?;
                Start::Builtin(first.as_str())
            }
        };
        let mut ch = Character::new(m.clone(), start, d.seed)?;
        ch.set_noise_scale(d.noise_scale)
            .map_err(|e| e.context("desc->noise_scale"))?;
        if let Some(s) = style {
            ch.set_style(s)?;
        }
        let h = CHARACTERS.insert(Guarded::new("character", CharacterIo::new(ch, io)))?;
        unsafe { out.write(h) };
        Ok(())
    })
}

/// Destroys a character. The handle is invalid at once (a call running on another thread
/// finishes first). The null handle (0) is accepted and ignored; a stale or foreign handle
/// returns `RSMT_STATUS_STALE_HANDLE`.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_destroy_character(character: RsmtCharacter) -> RsmtStatus {
    ffi_boundary!({
        if character == 0 {
            return Ok(());
        }
        drop(CHARACTERS.remove(character)?);
        // The model's last reference may have gone with it: free its batch engines too.
        release_batch_engines(false);
        Ok(())
    })
}

/// Attaches `style` (a style of the character's model) from the next step on, also in the
/// middle of a transition. The character holds its own reference: the style handle may be
/// destroyed afterwards. A target set since the last step is first planned under the previous
/// style (this may run the networks). On error the character is unchanged:
/// `RSMT_STATUS_INVALID_ARGUMENT` for a style of another model, the handle statuses for either
/// handle (the null style handle gives `RSMT_STATUS_NULL_HANDLE`).
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_set_style(character: RsmtCharacter, style: RsmtStyle) -> RsmtStatus {
    ffi_boundary!({
        let s = get_style(style)?;
        with_character(character, |c| c.character_mut().set_style(s))
    })
}

/// Encodes `clip` into a new style that the character owns and attaches it, as
/// `rsmt_create_style` then `rsmt_set_style` (the style has no handle). The clip is only read
/// during the call. Errors as `rsmt_create_style`; on error the character is unchanged.
///
/// # Safety
/// `clip` must point to a readable `rsmt_clip_view` (see its fields).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_set_style_clip(
    character: RsmtCharacter,
    clip: *const RsmtClipView,
) -> RsmtStatus {
    ffi_boundary!({
        with_character(character, |c| {
            let (poses, fps) = unsafe { clip_in(clip, c.character().model()) }?;
            c.character_mut().set_style_clip(&poses, fps).map(drop)
        })
    })
}

/// Fills `*desc` with the defaults listed at each field of `rsmt_target_desc`. Set
/// `desc->struct_size = sizeof(rsmt_target_desc)` first (it is kept); at most that many bytes
/// are written. `RSMT_STATUS_NULL_ARGUMENT` if `desc` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing
/// written) for a bad `struct_size`.
///
/// # Safety
/// `desc` must point to a writable `rsmt_target_desc` of `desc->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_target_desc_default(desc: *mut RsmtTargetDesc) -> RsmtStatus {
    ffi_boundary!({
        unsafe { write_default(desc, TARGET_DESC_V1_SIZE, RsmtTargetDesc::default(), "desc") }
    })
}

/// Plans a transition from the current state to `desc->target` over `desc->seconds` (also in
/// the middle of a transition: it re-plans from the current frame). The duration becomes
/// `round(seconds * fps)` model frames, clamped to the model's range; the transition's frames
/// carry `RSMT_FLAG_IN_TRANSITION`, its last `RSMT_FLAG_ARRIVED`, then the character holds.
/// A target whose root is farther from the character's than 8 m/s times the duration (more than
/// a sprint) is moved toward it along the line between them until it is that far, and the
/// transition is flagged `RSMT_FLAG_CLAMPED`. The noise is drawn from the character's seeded
/// stream (scaled by its noise scale). The networks run at the next step, or earlier in
/// `rsmt_prepare_target`.
///
/// Errors, with the character unchanged: `RSMT_STATUS_NULL_ARGUMENT` (`desc` or `desc->target`
/// NULL), `RSMT_STATUS_WRONG_SIZE` (`struct_size`, `pose_floats`), `RSMT_STATUS_INVALID_ARGUMENT`
/// (unknown flags, `target_prev` together with `RSMT_TARGET_USE_ROOT_VELOCITY`, seconds <= 0,
/// misaligned pointers, a zero quaternion), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite value
/// in a pose, the velocity or the seconds), the handle statuses, `RSMT_STATUS_BUSY`.
///
/// # Safety
/// `desc` must point to a readable `rsmt_target_desc` whose pose pointers hold
/// `pose_floats` floats each.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_set_target(
    character: RsmtCharacter,
    desc: *const RsmtTargetDesc,
) -> RsmtStatus {
    ffi_boundary!({
        let d = unsafe { read_struct(desc, TARGET_DESC_V1_SIZE, "desc") }?;
        if d.flags & !RSMT_TARGET_USE_ROOT_VELOCITY != 0 {
            return Err(Error::InvalidArgument(format!(
                "desc->flags = {:#x} has unknown bits (RSMT_TARGET_USE_ROOT_VELOCITY = 1)",
                d.flags
            )));
        }
        with_character(character, |c| {
            let n = c.pose_floats();
            let pf = d.pose_floats as usize;
            let target = unsafe { pose_arg(d.target, pf, n, "desc->target") }?;
            let prev = if d.target_prev.is_null() {
                None
            } else {
                Some(unsafe { pose_arg(d.target_prev, pf, n, "desc->target_prev") }?)
            };
            let vel = if d.flags & RSMT_TARGET_USE_ROOT_VELOCITY != 0 {
                if prev.is_some() {
                    return Err(Error::InvalidArgument(
                        "desc: give target_prev or RSMT_TARGET_USE_ROOT_VELOCITY, not both".into(),
                    ));
                }
                check_finite("desc->root_velocity", &d.root_velocity)?;
                Some(Vec3::from_array(d.root_velocity))
            } else {
                None
            };
            c.set_target(target, prev, vel, d.seconds).map(drop)
        })
    })
}

/// Overrides the initial phase of the next transition (the next `rsmt_set_target`): `n` floats,
/// which must equal `2 * rsmt_model_info.phase_channels`. Normally the phase is estimated; this
/// is for evaluation with ground-truth phase and for advanced use. Errors, with the character
/// unchanged: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE`, `RSMT_STATUS_NOT_FINITE`,
/// `RSMT_STATUS_INVALID_ARGUMENT` (misaligned), the handle statuses.
///
/// # Safety
/// `phase` must point to `n` readable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_set_phase(
    character: RsmtCharacter,
    phase: *const f32,
    n: usize,
) -> RsmtStatus {
    ffi_boundary!({
        if phase.is_null() {
            return Err(Error::NullArgument("phase".into()));
        }
        with_character(character, |c| {
            let want = c.character().model().layout().phase;
            if n != want {
                return Err(Error::WrongSize(format!(
                    "phase: {n} floats, this model's phase has {want}"
                )));
            }
            let p = unsafe { ptr::in_slice(phase, n, "phase") }?;
            c.character_mut().set_phase(p)
        })
    })
}

/// Appends a frame that the engine animated (`n == pose_floats` floats, the character's
/// convention) to the character's history, and ends any transition: the character holds this
/// pose. Errors, with the character unchanged: `RSMT_STATUS_NULL_ARGUMENT`,
/// `RSMT_STATUS_WRONG_SIZE`, `RSMT_STATUS_NOT_FINITE`, `RSMT_STATUS_INVALID_ARGUMENT`
/// (misaligned), the handle statuses.
///
/// # Safety
/// `pose` must point to `n` readable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_push_frame(
    character: RsmtCharacter,
    pose: *const f32,
    n: usize,
) -> RsmtStatus {
    ffi_boundary!({
        if pose.is_null() {
            return Err(Error::NullArgument("pose".into()));
        }
        with_character(character, |c| {
            let p = unsafe { pose_arg(pose, n, c.pose_floats(), "pose") }?;
            c.push_frame(p)
        })
    })
}

/// Advances the character one model frame (1 / fps seconds) and writes the pose into
/// `pose_out` (`n == pose_floats` floats, the character's convention) and the step's
/// `RSMT_FLAG_*` bits into `*flags` (may be NULL). A character without a transition holds its
/// last pose (`RSMT_FLAG_HOLDING`) and skips the networks. A steady-state step allocates nothing
/// in rsmt's own code.
///
/// Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE`, `RSMT_STATUS_INVALID_ARGUMENT`
/// (misaligned, no style), the handle statuses, `RSMT_STATUS_BUSY`, `RSMT_STATUS_INFERENCE`.
/// On error `pose_out` and `*flags` are unchanged and the character has not advanced.
///
/// # Safety
/// `pose_out` must point to `n` writable floats; `flags`, if not NULL, to a writable `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_step(
    character: RsmtCharacter,
    pose_out: *mut f32,
    n: usize,
    flags: *mut u32,
) -> RsmtStatus {
    ffi_boundary!({
        if pose_out.is_null() {
            return Err(Error::NullArgument("pose_out".into()));
        }
        unsafe { step_into(character, pose_out, n, flags, |ch, out| ch.step(out)) }
    })
}

/// Advances by `dt_seconds` of engine time (finite, >= 0): steps the model as many frames as
/// have elapsed (at most one second's worth per call; a longer gap is dropped) and writes the
/// pose interpolated between the last two model frames (positions lerp, rotations slerp), which
/// lags the newest model frame by up to one frame. `*flags` (may be NULL) gets the union of the
/// flags of the steps taken, or the current state when none was due. Mixing `rsmt_advance` and
/// `rsmt_step` on one character is allowed but `rsmt_step` does not update the interpolation.
/// Errors as `rsmt_step`, plus `RSMT_STATUS_NOT_FINITE` / `RSMT_STATUS_INVALID_ARGUMENT` for
/// `dt_seconds`; on error the outputs are unchanged. An error in the call's first model frame
/// leaves the character as it was; one in a later frame (when `dt_seconds` spans several)
/// keeps the frames stepped before it.
///
/// # Safety
/// As `rsmt_step`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_advance(
    character: RsmtCharacter,
    dt_seconds: f32,
    pose_out: *mut f32,
    n: usize,
    flags: *mut u32,
) -> RsmtStatus {
    ffi_boundary!({
        if pose_out.is_null() {
            return Err(Error::NullArgument("pose_out".into()));
        }
        if !dt_seconds.is_finite() {
            return Err(Error::NotFinite(format!("dt_seconds = {dt_seconds}")));
        }
        unsafe {
            step_into(character, pose_out, n, flags, |ch, out| {
                ch.advance(dt_seconds, out)
            })
        }
    })
}

/// The shared body of `rsmt_step` and `rsmt_advance`, after their checks that come first
/// (`pose_out` not NULL): checks the other outputs, runs `run` (through the character's
/// conversion into the caller's layout) and writes the flags.
///
/// # Safety
/// As `rsmt_step`.
unsafe fn step_into(
    character: RsmtCharacter,
    pose_out: *mut f32,
    n: usize,
    flags: *mut u32,
    run: impl FnOnce(&mut Character, &mut [f32]) -> Result<StepFlags>,
) -> Result<()> {
    let flags = opt_out(flags, "flags")?;
    with_character(character, |c| {
        let out = unsafe { pose_out_arg(pose_out, n, c.pose_floats(), "pose_out") }?;
        let f = c.step_with(out, run)?;
        if let Some(p) = flags {
            unsafe { p.write(f.bits()) };
        }
        Ok(())
    })
}

/// The root's motion between the last two poses the character emitted (by `rsmt_step` or
/// `rsmt_advance`; a pushed frame resets it to none), in the character's convention:
/// `delta_pos` (3 floats, may be NULL) the world displacement of the root, engine units (metres;
/// centimetres for Unreal); `delta_rot` (4 floats x, y, z, w, may be NULL) the root's rotation
/// change, a turn about the up axis. Errors: the handle statuses, `RSMT_STATUS_INVALID_ARGUMENT`
/// (misaligned); the outputs are unchanged on error.
///
/// # Safety
/// `delta_pos` and `delta_rot`, when not NULL, must point to 3 and 4 writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_root_motion(
    character: RsmtCharacter,
    delta_pos: *mut f32,
    delta_rot: *mut f32,
) -> RsmtStatus {
    ffi_boundary!({
        let dp = opt_out(delta_pos, "delta_pos")?;
        let dr = opt_out(delta_rot, "delta_rot")?;
        let (p, q) = with_character(character, |c| Ok(c.root_motion()))?;
        if let Some(dp) = dp {
            unsafe { std::ptr::copy_nonoverlapping(p.to_array().as_ptr(), dp, 3) };
        }
        if let Some(dr) = dr {
            unsafe { std::ptr::copy_nonoverlapping(q.to_array().as_ptr(), dr, 4) };
        }
        Ok(())
    })
}

/// Writes into `*frames` the model frames left in the current (or planned) transition: the
/// number of steps until the one flagged `RSMT_FLAG_ARRIVED`; 0 when holding. `*frames` is
/// unchanged on error.
///
/// # Safety
/// `frames` must point to a writable `uint32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_frames_left(
    character: RsmtCharacter,
    frames: *mut u32,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(frames, "frames")?;
        let v = with_character(character, |c| Ok(c.character().frames_left()))?;
        unsafe { out.write(v) };
        Ok(())
    })
}

/// Writes the character's current pose (the newest model frame: what `rsmt_step` last wrote,
/// or the newest history pose before any step; not `rsmt_advance`'s interpolation) into
/// `pose_out` (`n` floats, the character's convention and layout) without stepping it.
/// Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE`, the handle statuses,
/// `RSMT_STATUS_BUSY`; `pose_out` is unchanged on error.
///
/// # Safety
/// `pose_out` must point to `n` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_pose(
    character: RsmtCharacter,
    pose_out: *mut f32,
    n: usize,
) -> RsmtStatus {
    ffi_boundary!({
        with_character(character, |c| {
            if pose_out.is_null() {
                return Err(Error::NullArgument("pose_out".into()));
            }
            let out = unsafe { pose_out_arg(pose_out, n, c.pose_floats(), "pose_out") }?;
            c.current_pose(out)
        })
    })
}

/// Places the character: moves and turns its whole history rigidly so that its root stands at
/// `root_position` (3 floats) facing the heading of `root_rotation` (4 floats, x y z w; only its
/// turn about the up axis is used, its length does not matter), both in the character's
/// convention and units. Joint rotations are unchanged; root motion restarts from the new place.
/// Use it to spawn a character where it stands, or to teleport it. Refused with
/// `RSMT_STATUS_INVALID_ARGUMENT` during a transition or with a target pending (place it before
/// `rsmt_set_target`, or once it holds). Other errors: `RSMT_STATUS_NULL_ARGUMENT`,
/// `RSMT_STATUS_NOT_FINITE`, a zero `root_rotation` (`RSMT_STATUS_INVALID_ARGUMENT`), the handle
/// statuses, `RSMT_STATUS_BUSY`. On error the character is unchanged.
///
/// # Safety
/// `root_position` must point to 3 readable floats, `root_rotation` to 4.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_place_character(
    character: RsmtCharacter,
    root_position: *const f32,
    root_rotation: *const f32,
) -> RsmtStatus {
    ffi_boundary!({
        if root_position.is_null() {
            return Err(Error::NullArgument("root_position".into()));
        }
        if root_rotation.is_null() {
            return Err(Error::NullArgument("root_rotation".into()));
        }
        let p = unsafe { ptr::in_slice(root_position, 3, "root_position") }?;
        let r = unsafe { ptr::in_slice(root_rotation, 4, "root_rotation") }?;
        check_finite("root_position", p)?;
        check_finite("root_rotation", r)?;
        let len = r.iter().map(|v| v * v).sum::<f32>().sqrt();
        if len < crate::features::MIN_QUAT_NORM {
            return Err(Error::InvalidArgument(format!(
                "root_rotation is a zero quaternion (length {len:e})"
            )));
        }
        with_character(character, |c| {
            c.place(Vec3::from_slice(p), Quat::from_slice(r))
        })
    })
}

/// How far a transition's last pose ended from its target: filled by `rsmt_get_arrival`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RsmtArrival {
    /// In: `sizeof(rsmt_arrival)`. Unchanged by the call.
    pub struct_size: u32,
    /// 1 when the character has arrived since its last `rsmt_set_target` (the fields below
    /// describe that arrival), else 0 (and they are 0).
    pub arrived: u32,
    /// Distance between the arrival pose's root and the target's, metres (whatever the
    /// convention).
    pub root_distance: f32,
    /// Angle between their root headings about the up axis, radians in [0, pi].
    pub facing_error: f32,
    /// The largest angle between a joint's local rotation and the target's, radians in [0, pi],
    /// and that joint (model joint order).
    pub max_joint_angle: f32,
    pub joint: u32,
}

/// Writes the residual of the character's last arrival into `*arrival` (set
/// `arrival->struct_size = sizeof(rsmt_arrival)` first): what `RSMT_FLAG_ARRIVED` does not
/// promise. The networks aim at the target and the arrival step is their attempt; nothing snaps
/// the pose onto it, so check these numbers (or blend the last frames yourself) when a game needs
/// the exact target. The target a residual is measured against is the one planned: moved toward
/// the character when it was too far (`RSMT_FLAG_CLAMPED`). A saved state does not carry it.
/// Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE` (`struct_size`), the handle
/// statuses, `RSMT_STATUS_BUSY`; `*arrival` is unchanged on error.
///
/// # Safety
/// `arrival` must point to a writable `rsmt_arrival` of `arrival->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_arrival(
    character: RsmtCharacter,
    arrival: *mut RsmtArrival,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(arrival, "arrival")?;
        let size = unsafe { ptr::struct_size(out) };
        let want = std::mem::size_of::<RsmtArrival>();
        if size < want {
            return Err(Error::WrongSize(format!(
                "arrival->struct_size = {size}; sizeof(rsmt_arrival) is {want}"
            )));
        }
        let a = with_character(character, |c| Ok(c.character().arrival()))?;
        let v = match a {
            Some(a) => RsmtArrival {
                struct_size: size as u32,
                arrived: 1,
                root_distance: a.root_distance,
                facing_error: a.facing_error,
                max_joint_angle: a.max_joint_angle,
                joint: a.joint,
            },
            None => RsmtArrival {
                struct_size: size as u32,
                ..RsmtArrival::default()
            },
        };
        unsafe { out.write(v) };
        Ok(())
    })
}

/// Does the work a new target costs now, on the calling thread: the `target` and `phase`
/// networks and the warm-up steps of a target set since the character's last step. Its next
/// step then costs a steady step, and its poses are the ones it would have had without this
/// call. Use it to move the re-plan off the game thread: `rsmt_set_target`, then this call on a
/// worker, then the next frame's step (see THREADING in the header). Does nothing when no target
/// is pending. Errors: no style (`RSMT_STATUS_INVALID_ARGUMENT`), the handle statuses,
/// `RSMT_STATUS_BUSY` (the character is in use on another thread), `RSMT_STATUS_INFERENCE`; on
/// error the target stays pending.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_prepare_target(character: RsmtCharacter) -> RsmtStatus {
    ffi_boundary!({ with_character(character, |c| c.character_mut().prepare().map(|_| ())) })
}

/// `rsmt_prepare_target` for `count` characters at once, batched as `rsmt_step_batch` batches
/// (one run of each network per group of characters of one model). Characters without a pending
/// target are left alone. Statuses and failures as `rsmt_step_batch`: `status_out` (may be NULL)
/// gets each character's status; when some fail the others are prepared and the call returns
/// `RSMT_STATUS_PARTIAL` (or the first failure's status when none was); a failed character's
/// target stays pending. `characters` may be NULL when `count` is 0.
///
/// # Safety
/// `characters` must point to `count` readable handles; `status_out`, when not NULL, to `count`
/// writable entries.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_prepare_batch(
    characters: *const RsmtCharacter,
    count: usize,
    status_out: *mut RsmtStatus,
) -> RsmtStatus {
    ffi_boundary!({
        if count == 0 {
            return Ok(());
        }
        let hs = unsafe { ptr::in_slice(characters, count, "characters") }?;
        let mut fl = unsafe { Failures::new(count, std::ptr::null_mut(), status_out) }?;
        with_batch_ctx(|ctx| prepare_in(ctx, hs, &mut fl));
        fl.result(count, "prepared")
    })
}

/// Saves the whole character state (history, transition, style, noise stream, advance clock)
/// as a versioned blob, for rollback, replays and save games, using the two-call pattern:
/// `*needed` (may be NULL) always gets the blob's size in bytes. A size query (`buf` NULL,
/// `len` 0) returns `RSMT_STATUS_OK` and leaves `rsmt_last_error` alone; with a buffer smaller
/// than the blob the call returns `RSMT_STATUS_BUFFER_TOO_SMALL` and writes nothing into it. The blob restores only into a character of the same model
/// (`rsmt_restore_state`); the convention is not part of it.
///
/// # Safety
/// `buf` must point to `len` writable bytes; `needed`, if not NULL, to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_save_state(
    character: RsmtCharacter,
    buf: *mut c_void,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let needed = opt_out(needed, "needed")?;
        if buf.is_null() && len > 0 {
            return Err(Error::NullArgument("buf".into()));
        }
        let blob = with_character(character, |c| Ok(c.character().save_state()))?;
        if let Some(p) = needed {
            unsafe { p.write(blob.len()) };
        }
        if buf.is_null() {
            return Ok(()); // a size query
        }
        if len < blob.len() {
            return Err(Error::BufferTooSmall { needed: blob.len() });
        }
        let out = unsafe { ptr::out_slice(buf.cast::<u8>(), blob.len(), "buf") }?;
        out.copy_from_slice(&blob);
        Ok(())
    })
}

/// Restores a blob of `rsmt_save_state` (`len` bytes at `buf`, only read during the call). A
/// blob of another model (`RSMT_STATUS_INVALID_ARGUMENT`), of another blob version
/// (`RSMT_STATUS_VERSION_MISMATCH`), or a damaged one (`RSMT_STATUS_INVALID_ARGUMENT`) leaves the
/// character unchanged. `RSMT_STATUS_NULL_ARGUMENT` if `buf` is NULL.
///
/// # Safety
/// `buf` must point to `len` readable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_restore_state(
    character: RsmtCharacter,
    buf: *const c_void,
    len: usize,
) -> RsmtStatus {
    ffi_boundary!({
        if buf.is_null() {
            return Err(Error::NullArgument("buf".into()));
        }
        let blob = unsafe { ptr::in_slice(buf.cast::<u8>(), len, "buf") }?;
        with_character(character, |c| c.character_mut().restore_state(blob))
    })
}

// ---------------------------------------------------------------------------------------------
// batch

struct Failures<'s> {
    status_out: Option<&'s mut [RsmtStatus]>,
    flags_out: Option<&'s mut [u32]>,
    count: usize,
    first: Option<(usize, Error)>,
}

impl Failures<'_> {
    /// The per-character outputs of a batch call (either may be NULL), statuses set to OK.
    ///
    /// # Safety
    /// Non-NULL pointers must point to `count` writable entries.
    unsafe fn new<'s>(
        count: usize,
        flags_out: *mut u32,
        status_out: *mut RsmtStatus,
    ) -> Result<Failures<'s>> {
        let flags_out = match flags_out.is_null() {
            true => None,
            false => Some(unsafe { ptr::out_slice(flags_out, count, "flags_out") }?),
        };
        let mut status_out = match status_out.is_null() {
            true => None,
            false => Some(unsafe { ptr::out_slice(status_out, count, "status_out") }?),
        };
        if let Some(s) = status_out.as_deref_mut() {
            s.fill(RsmtStatus::Ok);
        }
        Ok(Failures {
            status_out,
            flags_out,
            count: 0,
            first: None,
        })
    }

    /// The call's status: OK, the failure when every character failed, else PARTIAL.
    fn result(self, count: usize, done: &str) -> Result<()> {
        match self.first {
            None => Ok(()),
            Some((i, e)) if self.count == count => Err(e.context(format!("characters[{i}]"))),
            Some((i, e)) => Err(Error::Partial(format!(
                "{} of {count} characters were not {done}; characters[{i}]: {e}",
                self.count
            ))),
        }
    }

    fn fail(&mut self, i: usize, e: Error) {
        if let Some(s) = self.status_out.as_deref_mut() {
            s[i] = RsmtStatus::from(&e);
        }
        if let Some(f) = self.flags_out.as_deref_mut() {
            f[i] = 0;
        }
        self.count += 1;
        if self.first.is_none() {
            self.first = Some((i, e));
        }
    }
}

/// Steps `count` characters one model frame each, as `rsmt_step` would one by one (equal
/// within 1e-5): characters of one model (and one style key length) run the networks
/// together, in the parts rsmt cuts the batch into (one run per part; a batch job runs the same
/// parts on other threads, see THREADING); holding characters skip them. Character `i`'s pose goes to
/// `poses_out + i * n_each` (its `pose_floats` floats, its own convention; `n_each` must be at
/// least the largest `pose_floats`, and floats past a character's pose are left alone), its
/// `RSMT_FLAG_*` bits to `flags_out[i]` and its status to `status_out[i]` (`flags_out` and
/// `status_out` may be NULL; each has `count` entries). `characters` may be NULL when `count`
/// is 0. A character may appear only once.
///
/// Returns `RSMT_STATUS_OK` when every character stepped. When some fail (a stale handle, a
/// character busy on another thread, `n_each` too small, a failed network run for its part)
/// the others still step: the call returns `RSMT_STATUS_PARTIAL`, or the first failure's status
/// when none stepped, and a failed character's `status_out` entry says why, its `flags_out`
/// entry is 0, its pose floats are unchanged and it has not advanced. Argument errors of the
/// call itself (`RSMT_STATUS_NULL_ARGUMENT` for NULL `characters` or `poses_out`,
/// `RSMT_STATUS_INVALID_ARGUMENT` for misaligned arrays or sizes that overflow) write nothing.
///
/// Threading: concurrent batches on different threads are fine when they share no character.
///
/// # Safety
/// `characters` must point to `count` readable handles; `poses_out` to `count * n_each`
/// writable floats; `flags_out` and `status_out`, when not NULL, to `count` writable entries.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_step_batch(
    characters: *const RsmtCharacter,
    count: usize,
    poses_out: *mut f32,
    n_each: usize,
    flags_out: *mut u32,
    status_out: *mut RsmtStatus,
) -> RsmtStatus {
    ffi_boundary!({
        unsafe {
            batch_call(
                characters,
                count,
                poses_out,
                n_each,
                flags_out,
                status_out,
                "stepped",
                |b| step_batch(b.scratch, b.chars, b.outs, b.stride, b.flags),
            )
        }
    })
}

/// A batch call's work on the characters it locked, with the context's scratch: native poses
/// out at `stride`, one flag each.
pub(super) struct BatchRun<'a, 'c> {
    pub scratch: &'a mut BatchScratch,
    pub clocks: &'a mut ClockScratch,
    pub chars: &'a mut [&'c mut Character],
    pub outs: &'a mut [f32],
    pub stride: usize,
    pub flags: &'a mut [StepFlags],
}

/// The body of `rsmt_step_batch` and `rsmt_advance_batch` (see them): checks the arguments,
/// locks the characters and runs `run` on them.
///
/// # Safety
/// As `rsmt_step_batch`.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn batch_call(
    characters: *const RsmtCharacter,
    count: usize,
    poses_out: *mut f32,
    n_each: usize,
    flags_out: *mut u32,
    status_out: *mut RsmtStatus,
    done: &str,
    run: impl FnOnce(BatchRun<'_, '_>) -> Result<()>,
) -> Result<()> {
    if count == 0 {
        return Ok(());
    }
    let hs = unsafe { ptr::in_slice(characters, count, "characters") }?;
    let total = count.checked_mul(n_each).ok_or_else(|| {
        Error::InvalidArgument(format!("count {count} * n_each {n_each} overflows"))
    })?;
    if poses_out.is_null() {
        return Err(Error::NullArgument("poses_out".into()));
    }
    let outs = unsafe { ptr::out_slice(poses_out, total, "poses_out") }?;
    let mut fl = unsafe { Failures::new(count, flags_out, status_out) }?;
    with_batch_ctx(|ctx| batch_in(ctx, hs, outs, n_each, &mut fl, run));
    fl.result(count, done)
}

/// Looks up and locks (without waiting) the characters of `hs` into `ctx.arcs` order: each
/// one that fails (stale, busy, a duplicate, no style, a pose larger than `n_each` when given)
/// is recorded in `fl`. Returns the locks; `ctx.locked_at[j]` is lock `j`'s index in `hs`.
fn lock_batch<'a>(
    arcs: &'a mut Vec<Arc<Guarded<CharacterIo>>>,
    at: &mut Vec<usize>,
    locked_at: &mut Vec<usize>,
    locks: &mut Vec<GuardedLock<'static, CharacterIo>>,
    hs: &[RsmtCharacter],
    n_each: Option<usize>,
    fl: &mut Failures<'_>,
) -> Vec<GuardedLock<'a, CharacterIo>> {
    arcs.clear();
    at.clear();
    locked_at.clear();
    for (i, &h) in hs.iter().enumerate() {
        match CHARACTERS.get(h) {
            Ok(a) => {
                arcs.push(a);
                at.push(i);
            }
            Err(e) => fl.fail(i, e),
        }
    }
    let arcs: &'a Vec<_> = arcs;
    let mut lk = recycle(std::mem::take(locks));
    for (k, a) in arcs.iter().enumerate() {
        let i = at[k];
        let g = match a.try_lock() {
            Ok(g) => g,
            Err(e) => {
                let dup = arcs[..k].iter().position(|b| Arc::ptr_eq(a, b));
                match dup {
                    Some(d) => fl.fail(
                        i,
                        Error::InvalidArgument(format!(
                            "characters[{i}] is the same character as characters[{}]",
                            at[d]
                        )),
                    ),
                    None => fl.fail(i, e),
                }
                continue;
            }
        };
        let n = g.pose_floats();
        if let Some(n_each) = n_each.filter(|&m| m < n) {
            fl.fail(
                i,
                Error::WrongSize(format!(
                    "n_each = {n_each}, characters[{i}]'s poses have {n} floats"
                )),
            );
            continue;
        }
        if g.character().style().is_none() {
            fl.fail(
                i,
                Error::InvalidArgument(format!("characters[{i}] has no style")),
            );
            continue;
        }
        lk.push(g);
        locked_at.push(i);
    }
    lk
}

fn prepare_in(ctx: &mut BatchCtx, hs: &[RsmtCharacter], fl: &mut Failures<'_>) {
    let BatchCtx {
        scratch,
        arcs,
        at,
        locked_at,
        locks,
        refs,
        ..
    } = ctx;
    let mut lk = lock_batch(arcs, at, locked_at, locks, hs, None, fl);
    if !lk.is_empty() {
        let mut rf = recycle(std::mem::take(refs));
        rf.extend(lk.iter_mut().map(|g| g.character_mut()));
        let r = prepare_batch(scratch, &mut rf);
        *refs = recycle(rf);
        if let Err(e) = r {
            // A failed group's targets are still pending: those are the failures.
            let e = match e {
                Error::Partial(m) => Error::Inference(m),
                e => e,
            };
            for (j, g) in lk.iter().enumerate() {
                if g.character().has_pending_target() {
                    fl.fail(locked_at[j], e.clone());
                }
            }
        }
    }
    *locks = recycle(lk);
    arcs.clear();
}

fn batch_in(
    ctx: &mut BatchCtx,
    hs: &[RsmtCharacter],
    outs: &mut [f32],
    n_each: usize,
    fl: &mut Failures<'_>,
    run: impl FnOnce(BatchRun<'_, '_>) -> Result<()>,
) {
    let BatchCtx {
        scratch,
        clocks,
        arcs,
        at,
        locked_at,
        out,
        flags,
        locks,
        refs,
    } = ctx;
    let mut lk = lock_batch(arcs, at, locked_at, locks, hs, Some(n_each), fl);
    let k = lk.len();
    if k > 0 {
        // Native model poses first (a rig pose may be shorter than its model's).
        let stride = lk
            .iter()
            .map(|g| g.character().pose_floats())
            .max()
            .unwrap_or(0);
        if out.len() < k * stride {
            out.resize(k * stride, 0.0);
        }
        flags.clear();
        flags.resize(k, StepFlags::NONE);
        let mut rf = recycle(std::mem::take(refs));
        rf.extend(lk.iter_mut().map(|g| g.character_mut()));
        let r = run(BatchRun {
            scratch,
            clocks,
            chars: &mut rf,
            outs: &mut out[..k * stride],
            stride,
            flags,
        });
        *refs = recycle(rf);
        let group_err = r.err().map(|e| match e {
            // Which group failed is in the flags; the inner status is in the message.
            Error::Partial(m) => Error::Inference(m),
            e => e,
        });
        for (j, g) in lk.iter_mut().enumerate() {
            let i = locked_at[j];
            if flags[j] == StepFlags::NONE {
                let e = group_err
                    .clone()
                    .unwrap_or_else(|| Error::Inference("the character was not stepped".into()));
                fl.fail(i, e);
                continue;
            }
            let (n, m) = (g.pose_floats(), g.character().pose_floats());
            let dst = &mut outs[i * n_each..i * n_each + n];
            if let Err(e) = g.pose_from_model(&out[j * stride..j * stride + m], dst) {
                fl.fail(i, e);
                continue;
            }
            if let Some(f) = fl.flags_out.as_deref_mut() {
                f[i] = flags[j].bits();
            }
        }
    }
    *locks = recycle(lk);
    arcs.clear();
}
