//! The retargeting part of the C API: describe a user rig, match it to a model's joints once
//! (`rsmt_create_retarget`), then attach it to characters (`rsmt_character_desc.retarget`) or
//! convert poses with it directly. The method is in `src/retarget/`, the conversion of poses
//! in `src/pose_io.rs`.

use std::ffi::c_char;
use std::sync::Arc;

use super::abi::{convention, strings};
use super::handles::{HandleKind, Registry};
use super::model::get_model;
use super::panic::ffi_boundary;
use super::pool::release_batch_engines;
use super::ptr::{self, read_struct, write_default};
use super::status::RsmtStatus;
use super::{RsmtModel, RsmtRetarget};
use crate::convention::Convention;
use crate::error::{Error, Result, check_finite};
use crate::features::check_pose_values;
use crate::model::Model;
use crate::pose_io::PoseIo;
use crate::retarget::{Reference, RetargetMap, RetargetOptions, Rig};

/// A user rig to retarget a model's motion onto (`rsmt_create_retarget`). Set `struct_size`,
/// call `rsmt_rig_desc_default`, then fill in the bones. Nothing in it is kept after the call.
///
/// Bone `k` has a name, a parent, and its rest local transform as the engine stores it, in
/// `convention`: the rotation and position relative to its parent bone, or, for a bone without
/// a parent, relative to the character's root (the object the engine moves; root motion and
/// `rsmt_step`'s root transform apply to it). The rig's bones are matched to the model's
/// joints by name: `pairs` first, then the humanoid names of Mixamo (`mixamorig:LeftArm`),
/// the UE Mannequin (`upperarm_l`), Unity's HumanBodyBones and Godot's humanoid profile
/// (`LeftUpperArm`), 100STYLE and Bandai Namco; the spine joints between the hips and the neck
/// are spread over each other; then equal names. Bones without a model joint keep their rest
/// pose; the model's hips must be matched.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct RsmtRigDesc {
    /// In: `sizeof(rsmt_rig_desc)`.
    pub struct_size: u32,
    /// Convention of the rest transforms below: one of `RSMT_CONVENTION_*`. Default
    /// `RSMT_CONVENTION_NATIVE`. (The poses of a character using the rig are in the character's
    /// own convention.)
    pub convention: u32,
    /// Bones K, at least 1. Default 0 (so it must be set).
    pub bone_count: u32,
    /// Entries of `pairs` (pairs, not strings). Default 0.
    pub pair_count: u32,
    /// `bone_count` NUL-terminated UTF-8 names, unique and non-empty.
    pub bone_names: *const *const c_char,
    /// `bone_count` parents: another bone's index, or -1 for a bone without a parent. Any order
    /// (a child may come before its parent), no cycles.
    pub parents: *const i32,
    /// `4 * bone_count` floats: each bone's rest local rotation, x y z w, unit length.
    pub rest_rotations: *const f32,
    /// `3 * bone_count` floats: each bone's rest local position, engine units.
    pub rest_offsets: *const f32,
    /// `2 * pair_count` NUL-terminated names, alternating model joint name
    /// (`rsmt_get_model_joint_name`) and rig bone name: matched before any automatic match.
    /// May be NULL when `pair_count` is 0. Default NULL.
    pub pairs: *const *const c_char,
    /// Rig lengths per model length (after the convention's unit change: 1 for a rig the
    /// model's size, whatever its units). Positions out (root, hips) are multiplied by it and
    /// positions in divided. 0 (the default): the rig's rest hip height above the root over
    /// the model's. Otherwise finite and > 0.
    pub scale: f32,
    /// Ignored (keeps the ABI 1.1 layout, whose struct ended with 4 bytes of padding here).
    pub reserved: u32,
    /// The model posture the rig's rest pose is matched against, which sets each bone's roll
    /// about its own axis: one of `RSMT_REFERENCE_*`. Default `RSMT_REFERENCE_AUTO`. (ABI 1.2;
    /// an ABI 1.1 `struct_size` gets the default.)
    pub reference: u32,
}

/// `rsmt_rig_desc.reference`: whichever of the two below is nearer the rig's rest pose (the
/// smaller mean angle between the model's and the rig's matched bone directions).
pub const RSMT_REFERENCE_AUTO: u32 = 0;
/// `rsmt_rig_desc.reference`: the model standing upright (the last frame of its `stand` start
/// clip, else of its first): for rigs that rest in a T- or A-pose, as engines import humanoids.
pub const RSMT_REFERENCE_UPRIGHT: u32 = 1;
/// `rsmt_rig_desc.reference`: the model skeleton's rest pose: for rigs built from the model's
/// own skeleton (its BVH imported into an engine).
pub const RSMT_REFERENCE_MODEL_REST: u32 = 2;

impl Default for RsmtRigDesc {
    fn default() -> RsmtRigDesc {
        RsmtRigDesc {
            struct_size: std::mem::size_of::<RsmtRigDesc>() as u32,
            convention: 0,
            bone_count: 0,
            pair_count: 0,
            bone_names: std::ptr::null(),
            parents: std::ptr::null(),
            rest_rotations: std::ptr::null(),
            rest_offsets: std::ptr::null(),
            pairs: std::ptr::null(),
            scale: 0.0,
            reserved: 0,
            reference: RSMT_REFERENCE_AUTO,
        }
    }
}

/// Facts about a retarget map (`rsmt_get_retarget_info`). Set `struct_size` first.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RsmtRetargetInfo {
    /// In: `sizeof(rsmt_retarget_info)`. Unchanged by the call.
    pub struct_size: u32,
    /// Bones K of the rig.
    pub bone_count: u32,
    /// Floats of a rig pose: `10 + 4*K` (root position 3, root rotation 4, the rig hips bone's
    /// local position 3, then one local rotation per rig bone, rig order).
    pub pose_floats: u32,
    /// Rig bones driven by a model joint; the others keep their rest pose.
    pub matched_bones: u32,
    /// The rig bone that the model's hips drive (its local position is the pose's floats 7..10).
    pub hips_bone: u32,
    /// Rig lengths per model length in use (given or derived).
    pub scale: f32,
    /// The reference in use: `RSMT_REFERENCE_UPRIGHT` or `RSMT_REFERENCE_MODEL_REST` (what
    /// `RSMT_REFERENCE_AUTO` chose). ABI 1.2.
    pub reference: u32,
}

/// `rsmt_rig_desc` of ABI 1.1 ended before `reserved` (and its padding).
const RIG_DESC_V1_SIZE: usize = std::mem::offset_of!(RsmtRigDesc, reserved) + 4;
/// `rsmt_retarget_info` of ABI 1.1 ended before `reference`.
const RETARGET_INFO_V1_SIZE: usize = std::mem::offset_of!(RsmtRetargetInfo, reference);

/// A retarget map behind a handle, with the model it was made for.
#[derive(Debug)]
pub struct FfiRetarget {
    pub map: Arc<RetargetMap>,
    pub model: Arc<Model>,
}

/// Every live retarget map. Characters using one hold their own `Arc`.
pub static RETARGETS: Registry<FfiRetarget> = Registry::new(HandleKind::Retarget);

/// The retarget map behind `h`, or a handle error.
pub fn get_retarget(h: RsmtRetarget) -> Result<Arc<FfiRetarget>> {
    RETARGETS.get(h)
}

/// The retarget map behind `h` (0 gives `None`), checked to be made for `model`.
pub(crate) fn retarget_for(
    h: RsmtRetarget,
    model: &Arc<Model>,
    what: &str,
) -> Result<Option<Arc<RetargetMap>>> {
    if h == 0 {
        return Ok(None);
    }
    let r = get_retarget(h).map_err(|e| e.context(what))?;
    if !Arc::ptr_eq(&r.model, model) {
        return Err(Error::InvalidArgument(format!(
            "{what} was made for another model"
        )));
    }
    Ok(Some(r.map.clone()))
}

/// Fills `*desc` with the defaults listed at each field of `rsmt_rig_desc`. Set
/// `desc->struct_size = sizeof(rsmt_rig_desc)` first (it is kept). `RSMT_STATUS_NULL_ARGUMENT`
/// if `desc` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing written) for a bad `struct_size`.
///
/// # Safety
/// `desc` must point to a writable `rsmt_rig_desc` of `desc->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_rig_desc_default(desc: *mut RsmtRigDesc) -> RsmtStatus {
    ffi_boundary!({
        unsafe { write_default(desc, RIG_DESC_V1_SIZE, RsmtRigDesc::default(), "desc") }
    })
}

/// Matches the rig `desc` to `model`'s joints (see `rsmt_rig_desc`) and returns a new retarget
/// handle in `*out`: immutable, shareable by any number of characters of `model`
/// (`rsmt_character_desc.retarget`) and usable from any thread. Takes microseconds. Destroy it
/// with `rsmt_destroy_retarget`; characters using it keep it alive.
///
/// Errors, `*out` unchanged: `RSMT_STATUS_NULL_ARGUMENT` (`desc`, `out` or an array NULL),
/// `RSMT_STATUS_WRONG_SIZE` (`struct_size`), `RSMT_STATUS_INVALID_ARGUMENT` (no bones, a name
/// empty, repeated or not UTF-8, a parent out of range or a cycle, a rest rotation not of unit
/// length, an unknown convention, a pair naming an unknown or already paired joint or bone, the
/// model's hips unmatched, a matched bone above the rig's hips, a bad scale, no scale given
/// for a rig whose hips are not above its root, or an unknown `reference`), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite
/// rest value or scale), the handle statuses for `model`. `rsmt_last_error` names the bone.
///
/// # Safety
/// `desc` must point to a readable `rsmt_rig_desc` whose arrays hold what its fields say;
/// `out` to a writable `rsmt_retarget`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_create_retarget(
    model: RsmtModel,
    desc: *const RsmtRigDesc,
    out: *mut RsmtRetarget,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(out, "out")?;
        let d = unsafe { read_struct(desc, RIG_DESC_V1_SIZE, "desc") }?;
        let conv = convention(d.convention, "desc->convention")?;
        let m = get_model(model)?;
        let k = d.bone_count as usize;
        if k == 0 {
            return Err(Error::InvalidArgument("desc->bone_count is 0".into()));
        }
        for (p, what) in [
            (d.bone_names.is_null(), "desc->bone_names"),
            (d.parents.is_null(), "desc->parents"),
            (d.rest_rotations.is_null(), "desc->rest_rotations"),
            (d.rest_offsets.is_null(), "desc->rest_offsets"),
        ] {
            if p {
                return Err(Error::NullArgument(what.into()));
            }
        }
        let names = unsafe { strings(d.bone_names, k, "desc->bone_names") }?;
        let parents = unsafe { ptr::in_slice(d.parents, k, "desc->parents") }?;
        let rot = unsafe { ptr::in_slice(d.rest_rotations, 4 * k, "desc->rest_rotations") }?;
        let off = unsafe { ptr::in_slice(d.rest_offsets, 3 * k, "desc->rest_offsets") }?;
        check_finite("desc->rest_rotations", rot)?;
        check_finite("desc->rest_offsets", off)?;
        let np = d.pair_count as usize;
        let pairs = if np == 0 {
            Vec::new()
        } else {
            if d.pairs.is_null() {
                return Err(Error::NullArgument("desc->pairs".into()));
            }
            let n2 = np
                .checked_mul(2)
                .ok_or_else(|| Error::InvalidArgument("desc->pair_count is too large".into()))?;
            let s = unsafe { strings(d.pairs, n2, "desc->pairs") }?;
            s.chunks_exact(2)
                .map(|c| (c[0].to_owned(), c[1].to_owned()))
                .collect()
        };
        let scale = if d.scale == 0.0 {
            None
        } else if !d.scale.is_finite() {
            return Err(Error::NotFinite(format!("desc->scale = {}", d.scale)));
        } else {
            Some(d.scale)
        };
        let rot: Vec<[f32; 4]> = rot
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect();
        let off: Vec<[f32; 3]> = off.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let rig = Rig::new(&names, parents, &rot, &off, conv)?;
        let reference = match d.reference {
            RSMT_REFERENCE_AUTO => Reference::Auto,
            RSMT_REFERENCE_UPRIGHT => Reference::Upright,
            RSMT_REFERENCE_MODEL_REST => Reference::ModelRest,
            r => {
                return Err(Error::InvalidArgument(format!(
                    "desc->reference = {r}: not one of RSMT_REFERENCE_AUTO (0), _UPRIGHT (1), \
                     _MODEL_REST (2)"
                )));
            }
        };
        let skel = m.skeleton();
        let opts = RetargetOptions {
            scale,
            pairs,
            reference,
            ..RetargetOptions::for_bundle(m.bundle())
        };
        let map = RetargetMap::new(skel, rig, &opts)?;
        let h = RETARGETS.insert(FfiRetarget {
            map: Arc::new(map),
            model: m,
        })?;
        unsafe { out.write(h) };
        Ok(())
    })
}

/// Destroys a retarget handle. Characters created with it keep using it. The null handle (0)
/// is accepted and ignored; a stale or foreign handle returns `RSMT_STATUS_STALE_HANDLE`.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_destroy_retarget(retarget: RsmtRetarget) -> RsmtStatus {
    ffi_boundary!({
        if retarget == 0 {
            return Ok(());
        }
        drop(RETARGETS.remove(retarget)?);
        // The model's last reference may have gone with it: free its batch engines too.
        release_batch_engines(false);
        Ok(())
    })
}

/// Writes facts about `retarget` into `*info` (at most `info->struct_size` bytes; set it to
/// `sizeof(rsmt_retarget_info)` first). `RSMT_STATUS_WRONG_SIZE` for a smaller `struct_size`;
/// `*info` is unchanged on error.
///
/// # Safety
/// `info` must point to a writable `rsmt_retarget_info` of `info->struct_size` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_retarget_info(
    retarget: RsmtRetarget,
    info: *mut RsmtRetargetInfo,
) -> RsmtStatus {
    ffi_boundary!({
        let info = ptr::out_ptr(info, "info")?;
        let size = unsafe { ptr::struct_size(info) };
        if size < RETARGET_INFO_V1_SIZE {
            return Err(Error::WrongSize(format!(
                "info->struct_size = {size}, expected sizeof(rsmt_retarget_info) = {RETARGET_INFO_V1_SIZE}"
            )));
        }
        let r = get_retarget(retarget)?;
        let v = RsmtRetargetInfo {
            struct_size: size as u32,
            bone_count: r.map.rig().num_bones() as u32,
            pose_floats: r.map.rig_pose_floats() as u32,
            matched_bones: r.map.matched_bones() as u32,
            hips_bone: r.map.rig_hips() as u32,
            scale: r.map.scale(),
            reference: match r.map.reference() {
                Reference::Upright => RSMT_REFERENCE_UPRIGHT,
                _ => RSMT_REFERENCE_MODEL_REST,
            },
        };
        unsafe { ptr::write_prefix(info, &v, size) };
        Ok(())
    })
}

/// Writes into `*joint` the model joint that drives rig bone `bone` (an index into the model's
/// joints, `rsmt_get_model_joint_name`), or -1 when the bone keeps its rest pose.
/// `RSMT_STATUS_INVALID_ARGUMENT` for a bone out of range; `*joint` is unchanged on error.
///
/// # Safety
/// `joint` must point to a writable `int32_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_get_retarget_bone_joint(
    retarget: RsmtRetarget,
    bone: u32,
    joint: *mut i32,
) -> RsmtStatus {
    ffi_boundary!({
        let out = ptr::out_ptr(joint, "joint")?;
        let r = get_retarget(retarget)?;
        let k = r.map.rig().num_bones();
        if bone as usize >= k {
            return Err(Error::InvalidArgument(format!(
                "bone {bone} out of range (the rig has {k} bones)"
            )));
        }
        let j = r.map.source_joint(bone as usize).map_or(-1, |j| j as i32);
        unsafe { out.write(j) };
        Ok(())
    })
}

/// Deprecated (ABI 1.5): the old name of `rsmt_get_retarget_bone_joint`, kept until ABI 2.
///
/// # Safety
/// As `rsmt_get_retarget_bone_joint`.
#[deprecated(note = "renamed rsmt_get_retarget_bone_joint in ABI 1.5")]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_retarget_bone_joint(
    retarget: RsmtRetarget,
    bone: u32,
    joint: *mut i32,
) -> RsmtStatus {
    unsafe { rsmt_get_retarget_bone_joint(retarget, bone, joint) }
}

/// One checked pose in and one out, for the direct conversions.
///
/// # Safety
/// As the callers'.
unsafe fn convert(
    retarget: RsmtRetarget,
    conv: u32,
    src: *const f32,
    n_src: usize,
    dst: *mut f32,
    n_dst: usize,
    to_rig: bool,
) -> Result<()> {
    let conv = convention(conv, "convention")?;
    if src.is_null() {
        return Err(Error::NullArgument(
            (if to_rig { "model_pose" } else { "rig_pose" }).into(),
        ));
    }
    if dst.is_null() {
        return Err(Error::NullArgument(
            (if to_rig {
                "rig_pose_out"
            } else {
                "model_pose_out"
            })
            .into(),
        ));
    }
    let r = get_retarget(retarget)?;
    let (ms, rs) = (r.map.model_pose_floats(), r.map.rig_pose_floats());
    let (want_src, want_dst) = if to_rig { (ms, rs) } else { (rs, ms) };
    if n_src != want_src || n_dst != want_dst {
        return Err(Error::WrongSize(format!(
            "{n_src} floats in and {n_dst} out: this map converts {want_src} into {want_dst}"
        )));
    }
    let s = unsafe { ptr::in_slice(src, n_src, "pose") }?;
    check_finite("pose", s)?;
    let d = unsafe { ptr::out_slice(dst, n_dst, "pose_out") }?;
    let mut io = PoseIo::new(conv, Some(r.map.clone()));
    let mut native = vec![0.0; ms];
    if to_rig {
        native.copy_from_slice(s);
        if conv != Convention::Native {
            conv.pose_from_engine(&mut native)?;
        }
        check_pose_values("pose", &native, ms)?;
        io.from_model(&native, d)
    } else {
        io.to_model(s, &mut native)?;
        check_pose_values("pose", &native, ms)?;
        if conv != Convention::Native {
            conv.pose_to_engine(&mut native)?;
        }
        d.copy_from_slice(&native);
        Ok(())
    }
}

/// Converts one model pose (`n` floats: the model's `pose_floats`) into a rig pose (`m` floats:
/// `rsmt_retarget_info.pose_floats`), both in `convention` (`RSMT_CONVENTION_*`): what a
/// character with this retarget emits. For offline tools; characters do it themselves.
/// Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE` (`n`, `m`),
/// `RSMT_STATUS_NOT_FINITE`, `RSMT_STATUS_INVALID_ARGUMENT` (convention, misaligned), the
/// handle statuses; `rig_pose_out` is unchanged on error.
///
/// # Safety
/// `model_pose` must point to `n` readable floats, `rig_pose_out` to `m` writable ones.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_retarget_to_rig(
    retarget: RsmtRetarget,
    convention: u32,
    model_pose: *const f32,
    n: usize,
    rig_pose_out: *mut f32,
    m: usize,
) -> RsmtStatus {
    ffi_boundary!({
        unsafe { convert(retarget, convention, model_pose, n, rig_pose_out, m, true) }
    })
}

/// Converts one rig pose (`m` floats) into a model pose (`n` floats), both in `convention`:
/// what a character with this retarget does with the poses it is given. Model joints without a
/// rig bone get their rest (identity) rotation. Errors as `rsmt_retarget_to_rig`.
///
/// # Safety
/// `rig_pose` must point to `m` readable floats, `model_pose_out` to `n` writable ones.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_retarget_from_rig(
    retarget: RsmtRetarget,
    convention: u32,
    rig_pose: *const f32,
    m: usize,
    model_pose_out: *mut f32,
    n: usize,
) -> RsmtStatus {
    ffi_boundary!({
        unsafe { convert(retarget, convention, rig_pose, m, model_pose_out, n, false) }
    })
}

/// Converts one pose (`n` floats: `10 + 4 * k` for a skeleton of k joints, bundle.md's pose
/// layout) from convention `from` into convention `to` (`RSMT_CONVENTION_*`): positions change
/// axes and units, rotations change axes and handedness; joint order and rest poses are
/// untouched (`rsmt_retarget_to_rig` maps between skeletons). `pose` and `pose_out` may be the
/// same buffer. Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE` (`n` not
/// `10 + 4 * k`), `RSMT_STATUS_INVALID_ARGUMENT` (an unknown convention, misaligned),
/// `RSMT_STATUS_NOT_FINITE`; `pose_out` is unchanged on error.
///
/// # Safety
/// `pose` must point to `n` readable floats and `pose_out` to `n` writable ones.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn rsmt_convert_pose(
    from: u32,
    to: u32,
    pose: *const f32,
    pose_out: *mut f32,
    n: usize,
) -> RsmtStatus {
    ffi_boundary!({
        let (from, to) = (convention(from, "from")?, convention(to, "to")?);
        if pose.is_null() {
            return Err(Error::NullArgument("pose".into()));
        }
        if pose_out.is_null() {
            return Err(Error::NullArgument("pose_out".into()));
        }
        if n < 10 || !(n - 10).is_multiple_of(4) {
            return Err(Error::WrongSize(format!(
                "n = {n}: a pose has 10 + 4 * joints floats"
            )));
        }
        let mut p = unsafe { ptr::in_slice(pose, n, "pose") }?.to_vec();
        check_finite("pose", &p)?;
        from.pose_from_engine(&mut p)?;
        to.pose_to_engine(&mut p)?;
        let out = unsafe { ptr::out_slice(pose_out, n, "pose_out") }?;
        out.copy_from_slice(&p);
        Ok(())
    })
}
