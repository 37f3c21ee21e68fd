//! The style part of the C API: clip views, encoding a clip once into a shareable style, the
//! built-in styles, and destroying style handles.

use std::ffi::c_char;
use std::sync::Arc;

use super::abi::{convention, poses_in};
use super::handles::{HandleKind, Registry};
use super::model::get_model;
use super::panic::ffi_boundary;
use super::pool::release_batch_engines;
use super::ptr::{self, read_struct};
use super::retarget::retarget_for;
use super::status::RsmtStatus;
use super::{RsmtModel, RsmtRetarget, RsmtStyle};
use crate::error::{Error, Result};
use crate::model::Model;
use crate::pose_io::PoseIo;
use crate::style::{Style, clip_length};

/// Every live style handle. A character using a style holds its own `Arc`, so destroying the
/// handle never pulls a style from under a character.
pub static STYLES: Registry<Style> = Registry::new(HandleKind::Style);

/// The style behind `style`, or a handle error.
pub fn get_style(style: RsmtStyle) -> Result<Arc<Style>> {
    STYLES.get(style)
}

/// A borrowed clip of poses: `frames` poses of `pose_floats` floats each, frame-major, in the
/// coordinate convention `convention`, sampled at `fps`. The library only reads it during the
/// call (the poses are copied or encoded at once); the caller keeps ownership.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct RsmtClipView {
    /// In: `sizeof(rsmt_clip_view)`.
    pub struct_size: u32,
    /// Poses in the clip. After resampling to the model's fps there must be between
    /// `rsmt_model_info.min_style_clip_frames` and `max_style_clip_frames` of them.
    pub frames: u32,
    /// Floats per pose; must equal `rsmt_model_info.pose_floats` (10 + 4*J).
    pub pose_floats: u32,
    /// Frame rate of the clip, frames per second, finite and > 0. A clip at another rate than
    /// the model's is resampled (positions lerp, rotations slerp).
    pub fps: f32,
    /// `frames * pose_floats` floats, 4-byte aligned; never NULL.
    pub poses: *const f32,
    /// The poses' coordinate convention: one of `RSMT_CONVENTION_*`.
    pub convention: u32,
    /// The poses' layout: 0 (the default) for the model's joints, or a retarget map of the
    /// same model (`rsmt_create_retarget`) for rig poses of its `pose_floats`. (ABI 1.1)
    pub retarget: RsmtRetarget,
}

impl Default for RsmtClipView {
    fn default() -> RsmtClipView {
        RsmtClipView {
            struct_size: std::mem::size_of::<RsmtClipView>() as u32,
            frames: 0,
            pose_floats: 0,
            fps: 0.0,
            poses: std::ptr::null(),
            convention: 0,
            retarget: 0,
        }
    }
}

/// `rsmt_clip_view` of ABI 1.0 ended before `retarget`.
const CLIP_VIEW_V1_SIZE: usize = std::mem::offset_of!(RsmtClipView, retarget);

/// The clip of a clip view as native model poses, with its fps.
///
/// # Safety
/// `clip`, if not NULL, must point to a readable `rsmt_clip_view` whose `poses` holds
/// `frames * pose_floats` floats.
pub(crate) unsafe fn clip_in(
    clip: *const RsmtClipView,
    model: &Arc<Model>,
) -> Result<(Vec<f32>, f32)> {
    let c = unsafe { read_struct(clip, CLIP_VIEW_V1_SIZE, "clip") }?;
    let conv = convention(c.convention, "clip->convention")?;
    let rt = retarget_for(c.retarget, model, "clip->retarget")?;
    let pose_floats = model.manifest().pose_floats();
    let mut io = PoseIo::new(conv, rt);
    if !(c.fps.is_finite() && c.fps > 0.0) {
        return Err(if c.fps.is_finite() {
            Error::InvalidArgument(format!("clip->fps = {} must be > 0", c.fps))
        } else {
            Error::NotFinite(format!("clip->fps = {}", c.fps))
        });
    }
    if c.frames == 0 {
        return Err(Error::InvalidArgument("clip->frames is 0".into()));
    }
    // A clip too long (or too short) for the model is refused before its poses are read: a huge
    // `frames` never makes the library walk off the end of the caller's buffer.
    if !c.poses.is_null() && c.pose_floats as usize == io.pose_floats(pose_floats) {
        clip_length(model.layout(), c.frames as usize, c.fps)?;
    }
    let raw = unsafe {
        poses_in(
            c.poses,
            c.frames as usize,
            c.pose_floats as usize,
            io.pose_floats(pose_floats),
            "clip->poses",
        )
    }?;
    Ok((
        io.many_to_model(&raw, c.frames as usize, pose_floats)?,
        c.fps,
    ))
}

/// Encodes a clip into a new style of `model` (runs the model's style encoder once: about a
/// millisecond for small models, more for big ones; call it off the game thread) and returns
/// its handle in `*out`. The style is immutable and may be attached to any number of
/// characters of this model, from any thread (`rsmt_set_style`). The clip is only read during
/// the call. Destroy the handle with `rsmt_destroy_style`; characters using the style keep it
/// alive.
///
/// Errors: `RSMT_STATUS_NULL_ARGUMENT` (`clip`, `clip->poses` or `out` NULL),
/// `RSMT_STATUS_WRONG_SIZE` (`clip->struct_size`, or `clip->pose_floats` not the model's),
/// `RSMT_STATUS_INVALID_ARGUMENT` (too few or too many frames, fps <= 0, unknown convention,
/// misaligned pointers), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite pose value or fps), the
/// handle statuses for `model`, `RSMT_STATUS_INFERENCE`. `*out` is unchanged on error.
///
/// # Safety
/// `clip` must point to a readable `rsmt_clip_view` (see its fields); `out` to a writable
/// `rsmt_style`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_create_style(
    model: RsmtModel,
    clip: *const RsmtClipView,
    out: *mut RsmtStyle,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(out, "out")?;
        let m = get_model(model)?;
        let (poses, fps) = unsafe { clip_in(clip, &m) }?;
        let s = Style::encode(&m, &poses, fps)?;
        let h = STYLES.insert_arc(s)?;
        unsafe { out.write(h) };
        Ok(())
    })
}

/// Returns in `*out` a new handle to the built-in style `name` of `model` (the names are listed
/// by `rsmt_get_model_style_name`). Every call gives a new handle to the same shared, immutable
/// style; destroy each with `rsmt_destroy_style`.
///
/// `name`: NUL-terminated UTF-8, never NULL. An unknown name returns
/// `RSMT_STATUS_INVALID_ARGUMENT`, and `rsmt_last_error` then lists the model's style names.
/// `*out` is unchanged on error.
///
/// # Safety
/// `name` must be a NUL-terminated string; `out` must point to a writable `rsmt_style`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_builtin_style(
    model: RsmtModel,
    name: *const c_char,
    out: *mut RsmtStyle,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(out, "out")?;
        let name = unsafe { ptr::in_str(name, "name") }?;
        let m = get_model(model)?;
        let s = Style::builtin(&m, name)?;
        let h = STYLES.insert_arc(s)?;
        unsafe { out.write(h) };
        Ok(())
    })
}

/// Destroys a style handle. The handle is invalid at once; characters that use the style keep
/// it until they get another one or are destroyed. The null handle (0) is accepted and
/// ignored; a stale or foreign handle returns `RSMT_STATUS_STALE_HANDLE`, a model or character
/// handle `RSMT_STATUS_WRONG_HANDLE_KIND`.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_destroy_style(style: RsmtStyle) -> RsmtStatus {
    ffi_boundary!({
        if style == 0 {
            return Ok(());
        }
        drop(STYLES.remove(style)?);
        // The model's last reference may have gone with it: free its batch engines too.
        release_batch_engines(false);
        Ok(())
    })
}
