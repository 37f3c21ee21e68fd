//! The model part of the C API: load, query, destroy.

use std::ffi::c_char;

use super::RsmtModel;
use super::abi;
use super::handles::{HandleKind, Registry};
use super::panic::ffi_boundary;
use super::pool::release_batch_engines;
use super::ptr::{self, read_struct, write_default};
use super::status::RsmtStatus;
use crate::error::{Error, Result};
use crate::model::{Model, ModelOptions};
use crate::nets::WeightFormat;

/// Every live model. Characters and styles hold `Arc` clones, so destroying a model frees it
/// only when the last of them goes.
pub static MODELS: Registry<Model> = Registry::new(HandleKind::Model);

/// The model behind `model`, or a handle error.
pub fn get_model(model: RsmtModel) -> Result<std::sync::Arc<Model>> {
    MODELS.get(model)
}

/// Facts about a model. Fill `struct_size` with `sizeof(rsmt_model_info)` before calling
/// `rsmt_get_model_info`; the library writes at most `struct_size` bytes, so a caller built against
/// an older, shorter version of this struct stays compatible.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RsmtModelInfo {
    /// In: `sizeof(rsmt_model_info)`. Unchanged by the call.
    pub struct_size: u32,
    /// Joints J, in bundle order (see `rsmt_get_model_joint_name`); joint 0 is the hips.
    pub joint_count: u32,
    /// Joints whose positions the networks predict (Jp).
    pub pos_joint_count: u32,
    /// Floats per pose: `10 + 4*J` (root position 3, root rotation quaternion x y z w 4, hips
    /// offset from the root 3, then one local rotation quaternion per joint).
    pub pose_floats: u32,
    /// Model frame rate, frames per second. One `rsmt_step` advances one model frame.
    pub fps: f32,
    /// Transition durations the sampler was trained on, model frames; longer or shorter
    /// requests are clamped (and flagged).
    pub min_duration_frames: u32,
    pub max_duration_frames: u32,
    /// Poses a style clip may have.
    pub min_style_clip_frames: u32,
    pub max_style_clip_frames: u32,
    /// Built-in styles (`rsmt_get_model_style_name`).
    pub style_count: u32,
    /// Built-in start clips (`rsmt_get_model_start_name`).
    pub start_count: u32,
    /// Minimum poses in a start history (the context length).
    pub min_start_frames: u32,
    /// Phase channels P (a phase vector has 2*P floats).
    pub phase_channels: u32,
    /// 1 if the bundle carries the phase autoencoder (`graph.pae`), else 0.
    pub has_pae: u32,
    /// ABI 1.3: how the model holds its weight matrices, an `RSMT_WEIGHTS_*` value.
    pub weights: u32,
    /// ABI 1.4: the bundle's format version (docs/bundle.md): 1 or 2.
    pub bundle_format: u32,
    /// ABI 1.4: 1 when every tensor of the bundle matched its SHA-256 digest at load (format
    /// 2); 0 for a format-1 bundle, which has no digests, so corruption could go unnoticed.
    pub verified: u32,
    /// ABI 1.4: 1 when the bundle records the joint rotations it was trained on, so steps can
    /// raise `RSMT_FLAG_OUT_OF_RANGE`; else 0.
    pub has_pose_range: u32,
}

/// Size of the first published `rsmt_model_info` (ABI 1.0, up to `has_pae`); smaller
/// `struct_size` values are rejected.
const MODEL_INFO_V1_SIZE: usize = std::mem::offset_of!(RsmtModelInfo, weights);

/// Weight matrices as f32: the default, and the path the golden tests hold to the reference.
pub const RSMT_WEIGHTS_F32: u32 = 0;
/// Weight matrices as IEEE f16, widened to f32 in the product: they take half the memory and a
/// step reads half the bytes (about twice as fast at batch 1); joints stay within 1 cm of f32's
/// over 40 frames (0.03 cm measured for an f32-stored bundle).
pub const RSMT_WEIGHTS_F16: u32 = 1;
/// Weight matrices as bfloat16: as `RSMT_WEIGHTS_F16`, with f32's range and less precision:
/// joints within 2 cm of f32's over 40 frames (1.45 cm measured on the default model). Prefer
/// `RSMT_WEIGHTS_F16`.
pub const RSMT_WEIGHTS_BF16: u32 = 2;

const WEIGHTS: [(u32, WeightFormat); 3] = [
    (RSMT_WEIGHTS_F32, WeightFormat::F32),
    (RSMT_WEIGHTS_F16, WeightFormat::F16),
    (RSMT_WEIGHTS_BF16, WeightFormat::Bf16),
];

fn weights_code(w: WeightFormat) -> u32 {
    WEIGHTS
        .iter()
        .find(|(_, f)| *f == w)
        .map_or(RSMT_WEIGHTS_F32, |(c, _)| *c)
}

/// How a model is loaded (ABI 1.3). Fill it with `rsmt_model_options_default` (after setting
/// `struct_size = sizeof(rsmt_model_options)`), then change what you need.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RsmtModelOptions {
    /// In: `sizeof(rsmt_model_options)`.
    pub struct_size: u32,
    /// How the networks hold their weight matrices: `RSMT_WEIGHTS_*`. Default
    /// `RSMT_WEIGHTS_F32`.
    pub weights: u32,
}

impl Default for RsmtModelOptions {
    fn default() -> Self {
        RsmtModelOptions {
            struct_size: std::mem::size_of::<RsmtModelOptions>() as u32,
            weights: RSMT_WEIGHTS_F32,
        }
    }
}

const MODEL_OPTIONS_V1_SIZE: usize = std::mem::size_of::<RsmtModelOptions>();

/// The options behind `options`, checked.
///
/// # Safety
/// `options` is NULL or points to a readable `rsmt_model_options`.
unsafe fn read_options(options: *const RsmtModelOptions) -> Result<ModelOptions> {
    let o = unsafe { read_struct(options, MODEL_OPTIONS_V1_SIZE, "options") }?;
    let weights = WEIGHTS
        .iter()
        .find(|(c, _)| *c == o.weights)
        .map(|(_, f)| *f)
        .ok_or_else(|| {
            Error::InvalidArgument(format!(
                "options->weights = {} is not an RSMT_WEIGHTS_* value (0 f32, 1 f16, 2 bf16)",
                o.weights
            ))
        })?;
    Ok(ModelOptions { weights })
}

/// Fills `*options` with the defaults listed at each field of `rsmt_model_options`. Set
/// `options->struct_size = sizeof(rsmt_model_options)` first (it is kept).
/// `RSMT_STATUS_NULL_ARGUMENT` if `options` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing written)
/// for a bad `struct_size`.
///
/// # Safety
/// `options` must point to a writable `rsmt_model_options` of `options->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_options_default(options: *mut RsmtModelOptions) -> RsmtStatus {
    ffi_boundary!({
        unsafe {
            write_default(
                options,
                MODEL_OPTIONS_V1_SIZE,
                RsmtModelOptions::default(),
                "options",
            )
        }
    })
}

fn register(m: Model, out: *mut RsmtModel) -> Result<()> {
    let h = MODELS.insert(m)?;
    // SAFETY: `out` was validated (non-NULL, aligned) by the caller before loading.
    unsafe { out.write(h) };
    Ok(())
}

/// Loads a `.rsmt` bundle file, validates it, builds and dry-runs its networks, and returns a
/// new model handle in `*out`. Takes tens to hundreds of milliseconds: call it off the game
/// thread. Destroy the model with `rsmt_destroy_model` (or `rsmt_destroy_all`).
///
/// `path`: NUL-terminated; UTF-8 on Windows, bytes elsewhere. `*out` is unchanged on error.
///
/// # Safety
/// `path` must be a NUL-terminated string; `out` must point to a writable `rsmt_model`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_load_model(path: *const c_char, out: *mut RsmtModel) -> RsmtStatus {
    ffi_boundary!({ unsafe { load_model(path, ModelOptions::default(), out) } })
}

/// As `rsmt_load_model`, with `options` (ABI 1.3). `RSMT_STATUS_NULL_ARGUMENT` if `options`
/// is NULL, `RSMT_STATUS_WRONG_SIZE` for a bad `options->struct_size`,
/// `RSMT_STATUS_INVALID_ARGUMENT` for an unknown `options->weights`. `*out` is unchanged on
/// error.
///
/// # Safety
/// As `rsmt_load_model`; `options` must point to a readable `rsmt_model_options`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_load_model_with_options(
    path: *const c_char,
    options: *const RsmtModelOptions,
    out: *mut RsmtModel,
) -> RsmtStatus {
    ffi_boundary!({
        let options = unsafe { read_options(options) }?;
        unsafe { load_model(path, options, out) }
    })
}

/// # Safety
/// As `rsmt_load_model`.
unsafe fn load_model(
    path: *const c_char,
    options: ModelOptions,
    out: *mut RsmtModel,
) -> Result<()> {
    let out = ptr::out_ptr(out, "out")?;
    let path = unsafe { ptr::in_cstr(path, "path") }?;
    #[cfg(unix)]
    let path = {
        use std::os::unix::ffi::OsStrExt;
        std::path::PathBuf::from(std::ffi::OsStr::from_bytes(path.to_bytes()))
    };
    #[cfg(not(unix))]
    let path = std::path::PathBuf::from(
        path.to_str()
            .map_err(|e| Error::InvalidArgument(format!("`path` is not UTF-8: {e}")))?,
    );
    register(Model::from_file_with(&path, options)?, out)
}

/// As `rsmt_load_model`, from `len` bytes in memory (copied; the buffer may be freed after the
/// call). `*out` is unchanged on error.
///
/// # Safety
/// `bytes` must point to `len` readable bytes; `out` to a writable `rsmt_model`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_load_model_from_memory(
    bytes: *const u8,
    len: usize,
    out: *mut RsmtModel,
) -> RsmtStatus {
    ffi_boundary!({ unsafe { load_model_from_memory(bytes, len, ModelOptions::default(), out) } })
}

/// As `rsmt_load_model_from_memory`, with `options` (ABI 1.3; errors as
/// `rsmt_load_model_with_options`). `*out` is unchanged on error.
///
/// # Safety
/// As `rsmt_load_model_from_memory`; `options` must point to a readable `rsmt_model_options`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_load_model_from_memory_with_options(
    bytes: *const u8,
    len: usize,
    options: *const RsmtModelOptions,
    out: *mut RsmtModel,
) -> RsmtStatus {
    ffi_boundary!({
        let options = unsafe { read_options(options) }?;
        unsafe { load_model_from_memory(bytes, len, options, out) }
    })
}

/// # Safety
/// As `rsmt_load_model_from_memory`.
unsafe fn load_model_from_memory(
    bytes: *const u8,
    len: usize,
    options: ModelOptions,
    out: *mut RsmtModel,
) -> Result<()> {
    let out = ptr::out_ptr(out, "out")?;
    if bytes.is_null() {
        return Err(Error::NullArgument("bytes".into()));
    }
    let data = unsafe { ptr::in_slice(bytes, len, "bytes") }?;
    register(Model::from_bytes_with(data, options)?, out)
}

/// Loads the model embedded in the library at build time (cargo feature `embed-default-model`,
/// on by default). Returns `RSMT_STATUS_UNSUPPORTED` when this build embeds none. `*out` is
/// unchanged on error.
///
/// # Safety
/// `out` must point to a writable `rsmt_model`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_load_default_model(out: *mut RsmtModel) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(out, "out")?;
        register(Model::load_default()?, out)
    })
}

/// As `rsmt_load_default_model`, with `options` (ABI 1.3; errors as
/// `rsmt_load_model_with_options`). `*out` is unchanged on error.
///
/// # Safety
/// `options` must point to a readable `rsmt_model_options`; `out` to a writable `rsmt_model`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_load_default_model_with_options(
    options: *const RsmtModelOptions,
    out: *mut RsmtModel,
) -> RsmtStatus {
    ffi_boundary!({
        let options = unsafe { read_options(options) }?;
        let out = ptr::out_ptr(out, "out")?;
        register(Model::load_default_with(options)?, out)
    })
}

/// Destroys a model handle. The handle is invalid at once; the model's memory is freed when
/// the last style or character made from it is destroyed too. The null handle (0) is accepted
/// and ignored; a stale or foreign handle returns `RSMT_STATUS_STALE_HANDLE`.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_destroy_model(model: RsmtModel) -> RsmtStatus {
    ffi_boundary!({
        if model == 0 {
            return Ok(());
        }
        drop(MODELS.remove(model)?);
        // The model's last reference may have gone with it: free its batch engines too.
        release_batch_engines(false);
        Ok(())
    })
}

/// Fills `*info` with facts about `model` (set `info->struct_size` first). `*info` is unchanged on error.
///
/// # Safety
/// `info` must point to a writable `rsmt_model_info` of `info->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_info(
    model: RsmtModel,
    info: *mut RsmtModelInfo,
) -> RsmtStatus {
    ffi_boundary!({
        let info = ptr::out_ptr(info, "info")?;
        let size = unsafe { ptr::struct_size(info) };
        if size < MODEL_INFO_V1_SIZE {
            return Err(Error::WrongSize(format!(
                "info->struct_size = {size}: the smallest rsmt_model_info (ABI 1.0) is \
                 {MODEL_INFO_V1_SIZE} bytes, this library's is {}",
                std::mem::size_of::<RsmtModelInfo>()
            )));
        }
        let m = get_model(model)?;
        let man = m.manifest();
        let v = RsmtModelInfo {
            struct_size: size as u32,
            joint_count: man.joint_count() as u32,
            pos_joint_count: man.pos_joint_count() as u32,
            pose_floats: man.pose_floats() as u32,
            fps: man.fps,
            min_duration_frames: man.durations.min_frames,
            max_duration_frames: man.durations.max_frames,
            min_style_clip_frames: man.style_clip.min_frames,
            max_style_clip_frames: man.style_clip.max_frames,
            style_count: man.styles.len() as u32,
            start_count: man.starts.len() as u32,
            min_start_frames: crate::bundle::MIN_CONTEXT_FRAMES as u32,
            phase_channels: man.dims.phase,
            has_pae: man.graphs.contains_key("pae") as u32,
            weights: weights_code(m.options().weights),
            bundle_format: m.bundle().format_version(),
            verified: m.bundle().verified() as u32,
            has_pose_range: m.pose_range().is_some() as u32,
        };
        unsafe { ptr::write_prefix(info, &v, size) };
        Ok(())
    })
}

fn indexed_name<'a>(list: &'a [String], index: u32, what: &str) -> Result<&'a str> {
    list.get(index as usize).map(String::as_str).ok_or_else(|| {
        Error::InvalidArgument(format!(
            "{what} index {index} is out of range (there are {})",
            list.len()
        ))
    })
}

/// Copies the name of joint `index` (bundle order, 0 <= index < joint_count) into `buf`:
/// UTF-8, NUL-terminated, two-call pattern (`*needed` gets the size with the NUL;
/// `RSMT_STATUS_BUFFER_TOO_SMALL` if `len` is smaller; `buf` may be NULL when `len` is 0).
///
/// # Safety
/// `buf` must point to `len` writable bytes; `needed`, if not NULL, to a writable `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_joint_name(
    model: RsmtModel,
    index: u32,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let m = get_model(model)?;
        let name = indexed_name(&m.manifest().skeleton.joints, index, "joint")?;
        unsafe { ptr::write_string(name, buf, len, needed) }
    })
}

/// Copies the name of built-in style `index` (display order, 0 <= index < style_count); as
/// `rsmt_get_model_joint_name`.
///
/// # Safety
/// As `rsmt_get_model_joint_name`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_style_name(
    model: RsmtModel,
    index: u32,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let m = get_model(model)?;
        let name = indexed_name(&m.manifest().styles, index, "style")?;
        unsafe { ptr::write_string(name, buf, len, needed) }
    })
}

/// Copies the name of built-in start clip `index` (0 <= index < start_count); as
/// `rsmt_get_model_joint_name`.
///
/// # Safety
/// As `rsmt_get_model_joint_name`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_start_name(
    model: RsmtModel,
    index: u32,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let m = get_model(model)?;
        let name = indexed_name(&m.manifest().starts, index, "start")?;
        unsafe { ptr::write_string(name, buf, len, needed) }
    })
}

/// Copies the model's short name (manifest `name`); as `rsmt_get_model_joint_name`.
///
/// # Safety
/// As `rsmt_get_model_joint_name`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_name(
    model: RsmtModel,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let m = get_model(model)?;
        unsafe { ptr::write_string(&m.manifest().name, buf, len, needed) }
    })
}

/// Copies the model's licence text (what its weights, styles and clips may be used for); as
/// `rsmt_get_model_joint_name`.
///
/// # Safety
/// As `rsmt_get_model_joint_name`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_licence(
    model: RsmtModel,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let m = get_model(model)?;
        unsafe { ptr::write_string(&m.manifest().licence, buf, len, needed) }
    })
}

/// Copies the parent index of every joint into `parents` (`count` >= joint_count entries;
/// `parents[0] = -1`, otherwise `0 <= parents[j] < j`). With a smaller `count` returns
/// `RSMT_STATUS_BUFFER_TOO_SMALL` and writes nothing. `*needed` (may be NULL) gets joint_count.
///
/// # Safety
/// `parents` must point to `count` writable `int32_t`; `needed`, if not NULL, to a `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_joint_parents(
    model: RsmtModel,
    parents: *mut i32,
    count: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let m = get_model(model)?;
        let src = &m.manifest().skeleton.parents;
        if !needed.is_null() {
            unsafe { ptr::out_ptr(needed, "needed")?.write(src.len()) };
        }
        if count < src.len() {
            return Err(Error::BufferTooSmall { needed: src.len() });
        }
        let out = unsafe { ptr::out_slice(parents, count, "parents") }?;
        out[..src.len()].copy_from_slice(src);
        Ok(())
    })
}

/// Copies every joint's rest offset from its parent into `offsets` (`count` >= 3 * joint_count
/// floats, x y z per joint, bundle order) in `convention`'s axes and units: with
/// `rsmt_get_model_joint_parents` and the names, the model's skeleton, for forward kinematics, foot
/// IK or debug drawing. Offset 0 is the hips' rest position above the root. With a smaller
/// `count` returns `RSMT_STATUS_BUFFER_TOO_SMALL` and writes nothing (a size query with
/// `offsets` NULL and `count` 0 returns `RSMT_STATUS_OK`); `*needed` (may be NULL) gets
/// 3 * joint_count. `RSMT_STATUS_INVALID_ARGUMENT` for an unknown convention.
///
/// # Safety
/// `offsets` must point to `count` writable floats; `needed`, if not NULL, to a `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_model_joint_offsets(
    model: RsmtModel,
    convention: u32,
    offsets: *mut f32,
    count: usize,
    needed: *mut usize,
) -> RsmtStatus {
    ffi_boundary!({
        let conv = abi::convention(convention, "convention")?;
        let m = get_model(model)?;
        let src = &m.manifest().skeleton.offsets;
        let want = 3 * src.len();
        if !needed.is_null() {
            unsafe { ptr::out_ptr(needed, "needed")?.write(want) };
        }
        if offsets.is_null() && count == 0 {
            return Ok(());
        }
        if count < want {
            return Err(Error::BufferTooSmall { needed: want });
        }
        let out = unsafe { ptr::out_slice(offsets, count, "offsets") }?;
        for (o, v) in out.chunks_exact_mut(3).zip(src) {
            // Offsets are vectors: the convention's axes and units, no translation.
            let e = conv.pos_to_engine(glam::Vec3::from_array(*v));
            o.copy_from_slice(&e.to_array());
        }
        Ok(())
    })
}

// The ABI 1.0 names of the getters above (renamed in ABI 1.5 after the header's
// `rsmt_get_<object>_...` getters): deprecated aliases, kept until ABI 2.

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_joint_name`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_joint_name`.
#[deprecated(note = "renamed rsmt_get_model_joint_name in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_joint_name(
    model: RsmtModel,
    index: u32,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_joint_name(model, index, buf, len, needed) }
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_style_name`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_style_name`.
#[deprecated(note = "renamed rsmt_get_model_style_name in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_style_name(
    model: RsmtModel,
    index: u32,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_style_name(model, index, buf, len, needed) }
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_start_name`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_start_name`.
#[deprecated(note = "renamed rsmt_get_model_start_name in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_start_name(
    model: RsmtModel,
    index: u32,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_start_name(model, index, buf, len, needed) }
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_name`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_name`.
#[deprecated(note = "renamed rsmt_get_model_name in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_name(
    model: RsmtModel,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_name(model, buf, len, needed) }
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_licence`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_licence`.
#[deprecated(note = "renamed rsmt_get_model_licence in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_licence(
    model: RsmtModel,
    buf: *mut c_char,
    len: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_licence(model, buf, len, needed) }
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_joint_parents`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_joint_parents`.
#[deprecated(note = "renamed rsmt_get_model_joint_parents in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_joint_parents(
    model: RsmtModel,
    parents: *mut i32,
    count: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_joint_parents(model, parents, count, needed) }
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_model_joint_offsets`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_model_joint_offsets`.
#[deprecated(note = "renamed rsmt_get_model_joint_offsets in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_model_joint_offsets(
    model: RsmtModel,
    convention: u32,
    offsets: *mut f32,
    count: usize,
    needed: *mut usize,
) -> RsmtStatus {
    unsafe { rsmt_get_model_joint_offsets(model, convention, offsets, count, needed) }
}
