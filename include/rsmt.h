/*
 * rsmt: real-time stylized motion transitions for game characters, an in-process runtime.
 *
 * LIFECYCLE
 *   rsmt_load_model / rsmt_load_model_from_memory / rsmt_load_default_model -> rsmt_model.
 *   Styles, retarget maps (rsmt_create_retarget) and characters are made from a model;
 *   destroy each with its rsmt_destroy_* call, or everything at once with rsmt_destroy_all
 *   (for engine domain reloads). A model, with everything rsmt built for it on any thread
 *   (batch scratch included), is freed when its handle and the last style, retarget map and
 *   character using it are destroyed. Threads that called rsmt may end at any time.
 *
 * HANDLES
 *   Opaque 64-bit ids (rsmt_model, rsmt_style, rsmt_retarget, rsmt_character,
 *   rsmt_batch_job); 0 is the null handle. A destroyed or never-issued handle gives RSMT_STATUS_STALE_HANDLE, a live handle
 *   of another kind RSMT_STATUS_WRONG_HANDLE_KIND, 0 RSMT_STATUS_NULL_HANDLE; never undefined
 *   behaviour. Objects are reference-counted inside: destroying a model, style or retarget
 *   map still used by characters invalidates its handle at once and frees it when the last
 *   user goes.
 *
 * ERRORS
 *   Every function that can fail returns rsmt_status (RSMT_STATUS_OK = 0). Out-parameters are
 *   written only on success. rsmt_status_string(status) gives a static description and
 *   rsmt_last_error(buf, len, &needed) this thread's detailed message of its last failure.
 *   NULL or misaligned pointers, wrong sizes and NaN/Inf inputs return errors and change
 *   nothing. Internal panics are caught and returned as RSMT_STATUS_PANIC.
 *
 * STRINGS
 *   UTF-8. Inputs are NUL-terminated. Outputs use the two-call pattern: pass (NULL, 0, &needed)
 *   to learn the size (NUL included), then a buffer of that size; a short buffer gets a
 *   truncated, NUL-terminated copy and RSMT_STATUS_BUFFER_TOO_SMALL. rsmt_save_state's size
 *   query (buf NULL, len 0) returns RSMT_STATUS_OK and leaves rsmt_last_error alone.
 *
 * THREADING
 *   Every function may be called from any thread. Models and styles are immutable and may be
 *   shared by any number of threads and characters. Different characters may be used
 *   concurrently from different threads; one character must not be used by two threads at
 *   once (detected calls return RSMT_STATUS_BUSY). rsmt_destroy_all must not overlap other
 *   calls. The last-error message is per thread. rsmt never starts threads of its own, and
 *   keeps no per-thread state but the last-error message: any thread may end at any time.
 *   Moving a re-plan off the game thread: rsmt_set_target (game thread), then
 *   rsmt_prepare_target or rsmt_prepare_batch on a worker (the target and phase networks and
 *   the warm-up), then the next rsmt_step / rsmt_step_batch (or rsmt_advance /
 *   rsmt_advance_batch) on the game thread costs a steady step; the worker's call must have
 *   returned before that step (else RSMT_STATUS_BUSY). Batch calls on different threads may
 *   run at once when they share no character.
 *   Batch steps on the engine's worker threads (a batch job, rsmt_create_batch_job):
 *   rsmt_prepare_step_job (or rsmt_prepare_advance_job) locks the characters, cuts the batch
 *   into parts and returns their number; rsmt_run_job_part(job, i) runs part i on the calling
 *   thread, and distinct parts of one job may run at once, on any threads, in any order (an
 *   IJobParallelFor, ParallelFor or WorkerThreadPool group task over the part indices);
 *   rsmt_finish_job, after every part has returned, writes the outputs and unlocks the
 *   characters. A part owns its characters, tract states and buffers: parts share only the
 *   immutable models and styles, and take no lock another part holds. A job's prepare and
 *   finish must not overlap each other or its parts, and each part runs once (misuse is
 *   detected: RSMT_STATUS_BUSY or RSMT_STATUS_INVALID_ARGUMENT, nothing run). From prepare to
 *   finish the job's characters are busy for every other call. Jobs that share no character
 *   are independent.
 *
 * DETERMINISM
 *   Bit-reproducible: the same calls with the same inputs and seeds give the same bits on
 *   every run on CPUs with the same features (AVX-512, AVX2 or neither), whatever the thread;
 *   rsmt_prepare_target before rsmt_step, or rsmt_prepare_batch before rsmt_step_batch of the
 *   same characters, gives the bits the step alone would have. A batch runs in parts that rsmt
 *   cuts from the batch alone (its characters in order, their models, styles and what each
 *   must do this frame), never from the threads: rsmt_step_batch and rsmt_advance_batch run
 *   them one after the other, a batch job (rsmt_prepare_step_job, rsmt_prepare_advance_job)
 *   on the host's threads, with the same bits, whatever the threads and their order. When no
 *   character is due more than one frame, rsmt_advance_batch steps the bits rsmt_step_batch
 *   gives the characters due a frame. Not
 *   bit-identical (within 1e-5 of each other): a character stepped by rsmt_step and by
 *   rsmt_step_batch, or advanced by rsmt_advance and by rsmt_advance_batch, or in batches of
 *   other compositions, since the networks' products sum in another order per batch size.
 *   For lockstep netcode, step (or advance, with the same dt) the same characters in the same
 *   batches, in the same order, on every peer.
 *
 * UNITS AND LAYOUTS
 *   Time: model frames at the model's fps (rsmt_model_info.fps); durations in seconds.
 *   rsmt_step steps one model frame; rsmt_advance and rsmt_advance_batch take engine time in
 *   seconds, step the frames it makes due and interpolate between the last two.
 *   Native convention: right-handed, +Y up, +Z the character's front, +X its left, metres.
 *   A pose is 10 + 4*J floats (rsmt_model_info.pose_floats): root position (3), root rotation
 *   quaternion (x, y, z, w), hips position relative to the root in the root's frame (3), then
 *   one local rotation quaternion (x, y, z, w) per joint in model joint order (joint 0, the
 *   hips, relative to the root). The root is the hips projected to the ground, with the
 *   facing yaw only. Arrays of poses are frame-major: pose f starts at f * pose_floats.
 *   Every value of a pose passed in (targets, pushed frames, histories, style clips, retarget
 *   conversions) must be finite (else RSMT_STATUS_NOT_FINITE) and within +-1e5, that is 100 km
 *   for positions in native metres (else RSMT_STATUS_INVALID_ARGUMENT); so must a root velocity
 *   in m/s. A quaternion shorter than 1e-3 (a zero rotation) is refused with
 *   RSMT_STATUS_INVALID_ARGUMENT naming it; any other length is accepted and normalised.
 *
 * VERSIONING
 *   RSMT_ABI_VERSION is the header's (major << 16) | minor; rsmt_abi_version() the library's.
 *   Structs that start with struct_size must have it set to sizeof(the struct) by the caller.
 *   ABI 1.5 added rsmt_advance_batch (rsmt_advance for many characters, batched like
 *   rsmt_step_batch) and renamed the getters that had no verb after the other getters'
 *   rsmt_get_<object>_* pattern: rsmt_model_joint_name -> rsmt_get_model_joint_name,
 *   likewise the model's style_name, start_name, name, licence, joint_parents and
 *   joint_offsets, and rsmt_retarget_bone_joint -> rsmt_get_retarget_bone_joint. The old
 *   names stay, deprecated (RSMT_DEPRECATED, a compiler warning where the compiler has one;
 *   define RSMT_DEPRECATED(note) as nothing before including this header to silence it),
 *   until ABI 2.
 *   ABI 1.6 added batch jobs, a batch step or advance that the engine's worker threads run in
 *   parts: the rsmt_batch_job handle, rsmt_create_batch_job, rsmt_destroy_batch_job,
 *   rsmt_prepare_step_job, rsmt_prepare_advance_job, rsmt_run_job_part and rsmt_finish_job.
 */

#ifndef RSMT_H
#define RSMT_H

/* Generated by cbindgen 0.29.4 from src/ffi/ (build.rs). Do not edit: run `RSMT_WRITE_HEADER=1 cargo build`. */

#include <stddef.h>
#include <stdint.h>
#ifndef RSMT_DEPRECATED
#if defined(__GNUC__) || defined(__clang__)
#define RSMT_DEPRECATED(note) __attribute__((deprecated(note)))
#elif defined(_MSC_VER)
#define RSMT_DEPRECATED(note) __declspec(deprecated(note))
#else
#define RSMT_DEPRECATED(note)
#endif
#endif

/**
 * ABI major version: bumped on any incompatible change to this header.
 */
#define RSMT_ABI_VERSION_MAJOR 1

/**
 * ABI minor version: bumped when functions or struct fields are added compatibly.
 */
#define RSMT_ABI_VERSION_MINOR 6

/**
 * `(major << 16) | minor` of the header; compare with `rsmt_abi_version()` at start-up: the
 * majors must be equal and the library's minor at least the header's.
 */
#define RSMT_ABI_VERSION 65542

/**
 * Step flag: the frame is part of a transition that has not reached its last frame.
 */
#define RSMT_FLAG_IN_TRANSITION 1

/**
 * Step flag: the frame is the transition's last one: the network's attempt at the target, on
 * time. It does not promise the pose equals the target; `rsmt_get_arrival` gives how far it is.
 */
#define RSMT_FLAG_ARRIVED 2

/**
 * Step flag: the requested duration was outside the model's range and was clamped.
 */
#define RSMT_FLAG_CLAMPED 4

/**
 * Step flag: no transition; the character holds its last frame.
 */
#define RSMT_FLAG_HOLDING 8

/**
 * Step flag: some joint's rotation in this pose is farther from the rotations the model was
 * trained on than any training frame, by over 15 degrees: the pose may be broken (a knee bent
 * backwards, the head turned round); a game may fall back to its own animation. Only models
 * whose bundle records the training range raise it (`rsmt_model_info.has_pose_range`).
 */
#define RSMT_FLAG_OUT_OF_RANGE 16

/**
 * Coordinate convention: right-handed, +Y up, +Z the character's front, +X its left, metres.
 */
#define RSMT_CONVENTION_NATIVE 0

/**
 * Coordinate convention: Unity. Left-handed, +Y up, +Z front, +X right, metres.
 */
#define RSMT_CONVENTION_UNITY 1

/**
 * Coordinate convention: Unreal, in actor space. Left-handed, +Z up, +X front, +Y right,
 * centimetres.
 */
#define RSMT_CONVENTION_UNREAL 2

/**
 * Coordinate convention: Godot. The native axes and units (Godot's model front is +Z).
 */
#define RSMT_CONVENTION_GODOT 3

/**
 * `rsmt_target_desc.flags`: derive the target's motion from `root_velocity` (the frame before
 * the target is the target moved back by `root_velocity / fps`). `target_prev` must be NULL.
 */
#define RSMT_TARGET_USE_ROOT_VELOCITY 1

/**
 * Weight matrices as f32: the default, and the path the golden tests hold to the reference.
 */
#define RSMT_WEIGHTS_F32 0

/**
 * Weight matrices as IEEE f16, widened to f32 in the product: they take half the memory and a
 * step reads half the bytes (about twice as fast at batch 1); joints stay within 1 cm of f32's
 * over 40 frames (0.03 cm measured for an f32-stored bundle).
 */
#define RSMT_WEIGHTS_F16 1

/**
 * Weight matrices as bfloat16: as `RSMT_WEIGHTS_F16`, with f32's range and less precision:
 * joints within 2 cm of f32's over 40 frames (1.45 cm measured on the default model). Prefer
 * `RSMT_WEIGHTS_F16`.
 */
#define RSMT_WEIGHTS_BF16 2

/**
 * `rsmt_rig_desc.reference`: whichever of the two below is nearer the rig's rest pose (the
 * smaller mean angle between the model's and the rig's matched bone directions).
 */
#define RSMT_REFERENCE_AUTO 0

/**
 * `rsmt_rig_desc.reference`: the model standing upright (the last frame of its `stand` start
 * clip, else of its first): for rigs that rest in a T- or A-pose, as engines import humanoids.
 */
#define RSMT_REFERENCE_UPRIGHT 1

/**
 * `rsmt_rig_desc.reference`: the model skeleton's rest pose: for rigs built from the model's
 * own skeleton (its BVH imported into an engine).
 */
#define RSMT_REFERENCE_MODEL_REST 2

/**
 * The result of every `rsmt_*` call that can fail. 32-bit; numbers are stable and never reused
 * (retired ones stay listed as comments). Blocks: 1xx arguments, 2xx handles, 3xx bundles and
 * files, 4xx running, 5xx this build, 9xx internal. Success with detail (a clamped duration, ...)
 * is reported in output flags, so `RSMT_STATUS_OK` is the only success value.
 * `rsmt_status_string` gives a static description; `rsmt_last_error` the detailed message.
 */
enum rsmt_status
#if defined(__cplusplus) || __STDC_VERSION__ >= 202311L
  : uint32_t
#endif // defined(__cplusplus) || __STDC_VERSION__ >= 202311L
 {
    /**
     * Success.
     */
    RSMT_STATUS_OK = 0,
    /**
     * A required pointer argument was NULL.
     */
    RSMT_STATUS_NULL_ARGUMENT = 100,
    /**
     * An argument is out of range, misaligned or otherwise unusable.
     */
    RSMT_STATUS_INVALID_ARGUMENT = 101,
    /**
     * An input value is NaN or infinite.
     */
    RSMT_STATUS_NOT_FINITE = 102,
    /**
     * A caller buffer is too small; the call's `needed` out-parameter says how large it must be.
     */
    RSMT_STATUS_BUFFER_TOO_SMALL = 103,
    /**
     * A `struct_size` or element count is wrong.
     */
    RSMT_STATUS_WRONG_SIZE = 104,
    /**
     * The handle's object was destroyed, or the handle was never issued.
     */
    RSMT_STATUS_STALE_HANDLE = 200,
    /**
     * A handle of another kind was passed (a style where a model was expected, ...).
     */
    RSMT_STATUS_WRONG_HANDLE_KIND = 201,
    /**
     * The null handle (0) was passed where an object is required.
     */
    RSMT_STATUS_NULL_HANDLE = 202,
    /**
     * The bundle's format version (or a caller struct's version) is not supported.
     */
    RSMT_STATUS_VERSION_MISMATCH = 300,
    /**
     * The bundle cannot be parsed (not safetensors, bad JSON, bad ONNX, truncated).
     */
    RSMT_STATUS_BUNDLE_FORMAT = 301,
    /**
     * The bundle parses but breaks the format contract (shapes, names, graph I/O).
     */
    RSMT_STATUS_BUNDLE_CONTRACT = 302,
    /**
     * Data does not fit the model's skeleton.
     */
    RSMT_STATUS_SKELETON_MISMATCH = 303,
    /**
     * A file could not be read.
     */
    RSMT_STATUS_IO = 304,
    /**
     * Running a network failed or produced unusable output.
     */
    RSMT_STATUS_INFERENCE = 400,
    /**
     * A batched call failed for some items; per-item statuses say which.
     */
    RSMT_STATUS_PARTIAL = 401,
    /**
     * An object was used from two threads at once, against the threading contract.
     */
    RSMT_STATUS_BUSY = 402,
    /**
     * This build lacks what the call needs (a cargo feature, an embedded model).
     */
    RSMT_STATUS_UNSUPPORTED = 500,
    /**
     * rsmt caught an internal panic (a bug; please report it with `rsmt_last_error`).
     */
    RSMT_STATUS_PANIC = 900,
    /**
     * The object is unusable because an earlier call panicked while using it; destroy it.
     */
    RSMT_STATUS_POISONED = 901,
    /**
     * Forces the enum to 32 bits. Never returned.
     */
    RSMT_STATUS_FORCE32 = 2147483647,
};
#ifndef __cplusplus
#if __STDC_VERSION__ >= 202311L
typedef enum rsmt_status rsmt_status;
#else
typedef uint32_t rsmt_status;
#endif // __STDC_VERSION__ >= 202311L
#endif // __cplusplus

/**
 * A style handle: encoded style caches, immutable and shareable. 0 is the null handle.
 */
typedef uint64_t rsmt_style;

/**
 * A retarget handle: a user rig matched to a model's joints, immutable and shareable. 0 is the
 * null handle.
 */
typedef uint64_t rsmt_retarget;

/**
 * How to create a character (`rsmt_create_character`). Set `struct_size`, call
 * `rsmt_character_desc_default`, then change what you need. Nothing in it is kept after the
 * call: names and poses are copied.
 */
typedef struct rsmt_character_desc {
    /**
     * In: `sizeof(rsmt_character_desc)`.
     */
    uint32_t struct_size;
    /**
     * Convention of every pose in and out of this character (`history` here, and every later
     * call): one of `RSMT_CONVENTION_*`. Default: `RSMT_CONVENTION_NATIVE`.
     */
    uint32_t convention;
    /**
     * Start from this built-in start clip (NUL-terminated UTF-8; `rsmt_get_model_start_name`
     * lists them), or NULL. At most one of `start_name` and `history` may be set; with
     * neither, the character starts on the model's first built-in start clip. Default NULL.
     */
    const char *start_name;
    /**
     * Or start from these poses: `history_frames * pose_floats` floats, frame-major, oldest
     * first, in `convention`; the last 10 are used. Default NULL.
     */
    const float *history;
    /**
     * Poses in `history`: at least 10 (`rsmt_model_info.min_start_frames`); must be 0 when
     * `history` is NULL. Default 0.
     */
    uint32_t history_frames;
    /**
     * Floats per pose of `history`: must equal `rsmt_model_info.pose_floats` when `history`
     * is set; ignored otherwise. Default 0.
     */
    uint32_t pose_floats;
    /**
     * Seed of the character's noise stream: the same seed and calls give the same motion.
     * Default 0.
     */
    uint64_t seed;
    /**
     * The style to start with, a style of the same model; 0 (the default) picks the model's
     * first built-in style. The character holds its own reference: the handle may be
     * destroyed after the call.
     */
    rsmt_style style;
    /**
     * Scales the noise of every transition: 0 gives the most likely motion (deterministic,
     * whatever the seed), 1 (the default) the trained distribution. Finite and >= 0.
     */
    float noise_scale;
    /**
     * A retarget map of the same model (`rsmt_create_retarget`), or 0 (the default) for the
     * model's own joints. With one, every pose in and out of this character (`history`,
     * targets, pushed frames, steps) is a rig pose of `rsmt_retarget_info.pose_floats` floats
     * (in `convention`), and root motion and target velocities are in the rig's scale. The
     * character holds its own reference: the handle may be destroyed after the call. (ABI 1.1)
     */
    rsmt_retarget retarget;
} rsmt_character_desc;

/**
 * A model handle: an immutable, shareable network bundle. 0 is the null handle.
 */
typedef uint64_t rsmt_model;

/**
 * A character handle: one animated instance with its own state. 0 is the null handle.
 */
typedef uint64_t rsmt_character;

/**
 * A borrowed clip of poses: `frames` poses of `pose_floats` floats each, frame-major, in the
 * coordinate convention `convention`, sampled at `fps`. The library only reads it during the
 * call (the poses are copied or encoded at once); the caller keeps ownership.
 */
typedef struct rsmt_clip_view {
    /**
     * In: `sizeof(rsmt_clip_view)`.
     */
    uint32_t struct_size;
    /**
     * Poses in the clip. After resampling to the model's fps there must be between
     * `rsmt_model_info.min_style_clip_frames` and `max_style_clip_frames` of them.
     */
    uint32_t frames;
    /**
     * Floats per pose; must equal `rsmt_model_info.pose_floats` (10 + 4*J).
     */
    uint32_t pose_floats;
    /**
     * Frame rate of the clip, frames per second, finite and > 0. A clip at another rate than
     * the model's is resampled (positions lerp, rotations slerp).
     */
    float fps;
    /**
     * `frames * pose_floats` floats, 4-byte aligned; never NULL.
     */
    const float *poses;
    /**
     * The poses' coordinate convention: one of `RSMT_CONVENTION_*`.
     */
    uint32_t convention;
    /**
     * The poses' layout: 0 (the default) for the model's joints, or a retarget map of the
     * same model (`rsmt_create_retarget`) for rig poses of its `pose_floats`. (ABI 1.1)
     */
    rsmt_retarget retarget;
} rsmt_clip_view;

/**
 * A transition request (`rsmt_set_target`). Set `struct_size`, call `rsmt_target_desc_default`,
 * then fill in the target. Nothing in it is kept after the call: the poses are copied.
 */
typedef struct rsmt_target_desc {
    /**
     * In: `sizeof(rsmt_target_desc)`.
     */
    uint32_t struct_size;
    /**
     * `RSMT_TARGET_*` bits; other bits are an error. Default 0.
     */
    uint32_t flags;
    /**
     * Floats per pose of `target` and `target_prev`: must equal `rsmt_model_info.pose_floats`.
     * Default 0 (so it must be set).
     */
    uint32_t pose_floats;
    /**
     * Duration of the transition, seconds: rounded to model frames and clamped to the
     * model's range (the steps then carry `RSMT_FLAG_CLAMPED`). Zero or negative is
     * `RSMT_STATUS_INVALID_ARGUMENT`, NaN or infinite `RSMT_STATUS_NOT_FINITE`. Default 1.
     */
    float seconds;
    /**
     * The pose to arrive at, in the character's convention; never NULL.
     */
    const float *target;
    /**
     * The pose one model frame before the target (gives the target's motion), or NULL: then
     * `root_velocity` when `RSMT_TARGET_USE_ROOT_VELOCITY` is set, else a still target.
     * Default NULL.
     */
    const float *target_prev;
    /**
     * Root velocity at the target, in the character's convention, engine units per second
     * (m/s; cm/s for Unreal). Read only with `RSMT_TARGET_USE_ROOT_VELOCITY`. Default 0.
     */
    float root_velocity[3];
} rsmt_target_desc;

/**
 * How far a transition's last pose ended from its target: filled by `rsmt_get_arrival`.
 */
typedef struct rsmt_arrival {
    /**
     * In: `sizeof(rsmt_arrival)`. Unchanged by the call.
     */
    uint32_t struct_size;
    /**
     * 1 when the character has arrived since its last `rsmt_set_target` (the fields below
     * describe that arrival), else 0 (and they are 0).
     */
    uint32_t arrived;
    /**
     * Distance between the arrival pose's root and the target's, metres (whatever the
     * convention).
     */
    float root_distance;
    /**
     * Angle between their root headings about the up axis, radians in [0, pi].
     */
    float facing_error;
    /**
     * The largest angle between a joint's local rotation and the target's, radians in [0, pi],
     * and that joint (model joint order).
     */
    float max_joint_angle;
    uint32_t joint;
} rsmt_arrival;

/**
 * A batch job handle: one batch step or advance cut into parts that the host's worker
 * threads run (`rsmt_create_batch_job`). 0 is the null handle. (ABI 1.6)
 */
typedef uint64_t rsmt_batch_job;

/**
 * How a model is loaded (ABI 1.3). Fill it with `rsmt_model_options_default` (after setting
 * `struct_size = sizeof(rsmt_model_options)`), then change what you need.
 */
typedef struct rsmt_model_options {
    /**
     * In: `sizeof(rsmt_model_options)`.
     */
    uint32_t struct_size;
    /**
     * How the networks hold their weight matrices: `RSMT_WEIGHTS_*`. Default
     * `RSMT_WEIGHTS_F32`.
     */
    uint32_t weights;
} rsmt_model_options;

/**
 * Facts about a model. Fill `struct_size` with `sizeof(rsmt_model_info)` before calling
 * `rsmt_get_model_info`; the library writes at most `struct_size` bytes, so a caller built against
 * an older, shorter version of this struct stays compatible.
 */
typedef struct rsmt_model_info {
    /**
     * In: `sizeof(rsmt_model_info)`. Unchanged by the call.
     */
    uint32_t struct_size;
    /**
     * Joints J, in bundle order (see `rsmt_get_model_joint_name`); joint 0 is the hips.
     */
    uint32_t joint_count;
    /**
     * Joints whose positions the networks predict (Jp).
     */
    uint32_t pos_joint_count;
    /**
     * Floats per pose: `10 + 4*J` (root position 3, root rotation quaternion x y z w 4, hips
     * offset from the root 3, then one local rotation quaternion per joint).
     */
    uint32_t pose_floats;
    /**
     * Model frame rate, frames per second. One `rsmt_step` advances one model frame.
     */
    float fps;
    /**
     * Transition durations the sampler was trained on, model frames; longer or shorter
     * requests are clamped (and flagged).
     */
    uint32_t min_duration_frames;
    uint32_t max_duration_frames;
    /**
     * Poses a style clip may have.
     */
    uint32_t min_style_clip_frames;
    uint32_t max_style_clip_frames;
    /**
     * Built-in styles (`rsmt_get_model_style_name`).
     */
    uint32_t style_count;
    /**
     * Built-in start clips (`rsmt_get_model_start_name`).
     */
    uint32_t start_count;
    /**
     * Minimum poses in a start history (the context length).
     */
    uint32_t min_start_frames;
    /**
     * Phase channels P (a phase vector has 2*P floats).
     */
    uint32_t phase_channels;
    /**
     * 1 if the bundle carries the phase autoencoder (`graph.pae`), else 0.
     */
    uint32_t has_pae;
    /**
     * ABI 1.3: how the model holds its weight matrices, an `RSMT_WEIGHTS_*` value.
     */
    uint32_t weights;
    /**
     * ABI 1.4: the bundle's format version (docs/bundle.md): 1 or 2.
     */
    uint32_t bundle_format;
    /**
     * ABI 1.4: 1 when every tensor of the bundle matched its SHA-256 digest at load (format
     * 2); 0 for a format-1 bundle, which has no digests, so corruption could go unnoticed.
     */
    uint32_t verified;
    /**
     * ABI 1.4: 1 when the bundle records the joint rotations it was trained on, so steps can
     * raise `RSMT_FLAG_OUT_OF_RANGE`; else 0.
     */
    uint32_t has_pose_range;
} rsmt_model_info;

/**
 * A user rig to retarget a model's motion onto (`rsmt_create_retarget`). Set `struct_size`,
 * call `rsmt_rig_desc_default`, then fill in the bones. Nothing in it is kept after the call.
 *
 * Bone `k` has a name, a parent, and its rest local transform as the engine stores it, in
 * `convention`: the rotation and position relative to its parent bone, or, for a bone without
 * a parent, relative to the character's root (the object the engine moves; root motion and
 * `rsmt_step`'s root transform apply to it). The rig's bones are matched to the model's
 * joints by name: `pairs` first, then the humanoid names of Mixamo (`mixamorig:LeftArm`),
 * the UE Mannequin (`upperarm_l`), Unity's HumanBodyBones and Godot's humanoid profile
 * (`LeftUpperArm`), 100STYLE and Bandai Namco; the spine joints between the hips and the neck
 * are spread over each other; then equal names. Bones without a model joint keep their rest
 * pose; the model's hips must be matched.
 */
typedef struct rsmt_rig_desc {
    /**
     * In: `sizeof(rsmt_rig_desc)`.
     */
    uint32_t struct_size;
    /**
     * Convention of the rest transforms below: one of `RSMT_CONVENTION_*`. Default
     * `RSMT_CONVENTION_NATIVE`. (The poses of a character using the rig are in the character's
     * own convention.)
     */
    uint32_t convention;
    /**
     * Bones K, at least 1. Default 0 (so it must be set).
     */
    uint32_t bone_count;
    /**
     * Entries of `pairs` (pairs, not strings). Default 0.
     */
    uint32_t pair_count;
    /**
     * `bone_count` NUL-terminated UTF-8 names, unique and non-empty.
     */
    const char *const *bone_names;
    /**
     * `bone_count` parents: another bone's index, or -1 for a bone without a parent. Any order
     * (a child may come before its parent), no cycles.
     */
    const int32_t *parents;
    /**
     * `4 * bone_count` floats: each bone's rest local rotation, x y z w, unit length.
     */
    const float *rest_rotations;
    /**
     * `3 * bone_count` floats: each bone's rest local position, engine units.
     */
    const float *rest_offsets;
    /**
     * `2 * pair_count` NUL-terminated names, alternating model joint name
     * (`rsmt_get_model_joint_name`) and rig bone name: matched before any automatic match.
     * May be NULL when `pair_count` is 0. Default NULL.
     */
    const char *const *pairs;
    /**
     * Rig lengths per model length (after the convention's unit change: 1 for a rig the
     * model's size, whatever its units). Positions out (root, hips) are multiplied by it and
     * positions in divided. 0 (the default): the rig's rest hip height above the root over
     * the model's. Otherwise finite and > 0.
     */
    float scale;
    /**
     * Ignored (keeps the ABI 1.1 layout, whose struct ended with 4 bytes of padding here).
     */
    uint32_t reserved;
    /**
     * The model posture the rig's rest pose is matched against, which sets each bone's roll
     * about its own axis: one of `RSMT_REFERENCE_*`. Default `RSMT_REFERENCE_AUTO`. (ABI 1.2;
     * an ABI 1.1 `struct_size` gets the default.)
     */
    uint32_t reference;
} rsmt_rig_desc;

/**
 * Facts about a retarget map (`rsmt_get_retarget_info`). Set `struct_size` first.
 */
typedef struct rsmt_retarget_info {
    /**
     * In: `sizeof(rsmt_retarget_info)`. Unchanged by the call.
     */
    uint32_t struct_size;
    /**
     * Bones K of the rig.
     */
    uint32_t bone_count;
    /**
     * Floats of a rig pose: `10 + 4*K` (root position 3, root rotation 4, the rig hips bone's
     * local position 3, then one local rotation per rig bone, rig order).
     */
    uint32_t pose_floats;
    /**
     * Rig bones driven by a model joint; the others keep their rest pose.
     */
    uint32_t matched_bones;
    /**
     * The rig bone that the model's hips drive (its local position is the pose's floats 7..10).
     */
    uint32_t hips_bone;
    /**
     * Rig lengths per model length in use (given or derived).
     */
    float scale;
    /**
     * The reference in use: `RSMT_REFERENCE_UPRIGHT` or `RSMT_REFERENCE_MODEL_REST` (what
     * `RSMT_REFERENCE_AUTO` chose). ABI 1.2.
     */
    uint32_t reference;
} rsmt_retarget_info;

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

/**
 * The library's ABI version, `(major << 16) | minor` (compare with `RSMT_ABI_VERSION`).
 */
uint32_t rsmt_abi_version(void);

/**
 * Static, NUL-terminated library version, e.g. "0.1.0 (tract-onnx 0.23.10)". Never NULL; do
 * not free.
 */
const char *rsmt_version_string(void);

/**
 * Destroys every model, style, retarget map, character and batch job at once (for engine domain
 * reloads). All handles become stale. Must not run concurrently with other calls that use
 * those handles.
 */
rsmt_status rsmt_destroy_all(void);

/**
 * Fills `*desc` with the defaults listed at each field of `rsmt_character_desc`. Set
 * `desc->struct_size = sizeof(rsmt_character_desc)` first (it is kept); at most that many bytes
 * are written. `RSMT_STATUS_NULL_ARGUMENT` if `desc` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing
 * written) for a bad `struct_size`.
 *
 * # Safety
 * `desc` must point to a writable `rsmt_character_desc` of `desc->struct_size` bytes.
 */
rsmt_status rsmt_character_desc_default(struct rsmt_character_desc *desc);

/**
 * Creates a character of `model` at rest on its start (see `rsmt_character_desc`) and returns
 * its handle in `*out`. Takes well under a millisecond; the first step of a transition runs
 * the warm-up. The character holds its own reference to the model and style: their handles
 * may be destroyed while it lives. Destroy it with `rsmt_destroy_character` (or
 * `rsmt_destroy_all`).
 *
 * Errors: `RSMT_STATUS_NULL_ARGUMENT` (`desc` or `out` NULL, `history` NULL with
 * `history_frames > 0`), `RSMT_STATUS_WRONG_SIZE` (`struct_size`, `pose_floats` not the model's,
 * fewer than 10 history poses), `RSMT_STATUS_INVALID_ARGUMENT` (both `start_name` and `history`
 * set, an unknown start name, an unknown convention, a negative `noise_scale`, a style of
 * another model), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite history value or noise scale),
 * the handle statuses for `model` and `desc->style`. `*out` is unchanged on error.
 *
 * # Safety
 * `desc` must point to a readable `rsmt_character_desc` whose pointers follow its field
 * docs; `out` to a writable `rsmt_character`.
 */
rsmt_status rsmt_create_character(rsmt_model model,
                                  const struct rsmt_character_desc *desc,
                                  rsmt_character *out);

/**
 * Destroys a character. The handle is invalid at once (a call running on another thread
 * finishes first). The null handle (0) is accepted and ignored; a stale or foreign handle
 * returns `RSMT_STATUS_STALE_HANDLE`.
 */
rsmt_status rsmt_destroy_character(rsmt_character character);

/**
 * Attaches `style` (a style of the character's model) from the next step on, also in the
 * middle of a transition. The character holds its own reference: the style handle may be
 * destroyed afterwards. A target set since the last step is first planned under the previous
 * style (this may run the networks). On error the character is unchanged:
 * `RSMT_STATUS_INVALID_ARGUMENT` for a style of another model, the handle statuses for either
 * handle (the null style handle gives `RSMT_STATUS_NULL_HANDLE`).
 */
rsmt_status rsmt_set_style(rsmt_character character,
                           rsmt_style style);

/**
 * Encodes `clip` into a new style that the character owns and attaches it, as
 * `rsmt_create_style` then `rsmt_set_style` (the style has no handle). The clip is only read
 * during the call. Errors as `rsmt_create_style`; on error the character is unchanged.
 *
 * # Safety
 * `clip` must point to a readable `rsmt_clip_view` (see its fields).
 */
rsmt_status rsmt_set_style_clip(rsmt_character character,
                                const struct rsmt_clip_view *clip);

/**
 * Fills `*desc` with the defaults listed at each field of `rsmt_target_desc`. Set
 * `desc->struct_size = sizeof(rsmt_target_desc)` first (it is kept); at most that many bytes
 * are written. `RSMT_STATUS_NULL_ARGUMENT` if `desc` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing
 * written) for a bad `struct_size`.
 *
 * # Safety
 * `desc` must point to a writable `rsmt_target_desc` of `desc->struct_size` bytes.
 */
rsmt_status rsmt_target_desc_default(struct rsmt_target_desc *desc);

/**
 * Plans a transition from the current state to `desc->target` over `desc->seconds` (also in
 * the middle of a transition: it re-plans from the current frame). The duration becomes
 * `round(seconds * fps)` model frames, clamped to the model's range; the transition's frames
 * carry `RSMT_FLAG_IN_TRANSITION`, its last `RSMT_FLAG_ARRIVED`, then the character holds.
 * A target whose root is farther from the character's than 8 m/s times the duration (more than
 * a sprint) is moved toward it along the line between them until it is that far, and the
 * transition is flagged `RSMT_FLAG_CLAMPED`. The noise is drawn from the character's seeded
 * stream (scaled by its noise scale). The networks run at the next step, or earlier in
 * `rsmt_prepare_target`.
 *
 * Errors, with the character unchanged: `RSMT_STATUS_NULL_ARGUMENT` (`desc` or `desc->target`
 * NULL), `RSMT_STATUS_WRONG_SIZE` (`struct_size`, `pose_floats`), `RSMT_STATUS_INVALID_ARGUMENT`
 * (unknown flags, `target_prev` together with `RSMT_TARGET_USE_ROOT_VELOCITY`, seconds <= 0,
 * misaligned pointers, a zero quaternion), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite value
 * in a pose, the velocity or the seconds), the handle statuses, `RSMT_STATUS_BUSY`.
 *
 * # Safety
 * `desc` must point to a readable `rsmt_target_desc` whose pose pointers hold
 * `pose_floats` floats each.
 */
rsmt_status rsmt_set_target(rsmt_character character,
                            const struct rsmt_target_desc *desc);

/**
 * Overrides the initial phase of the next transition (the next `rsmt_set_target`): `n` floats,
 * which must equal `2 * rsmt_model_info.phase_channels`. Normally the phase is estimated; this
 * is for evaluation with ground-truth phase and for advanced use. Errors, with the character
 * unchanged: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE`, `RSMT_STATUS_NOT_FINITE`,
 * `RSMT_STATUS_INVALID_ARGUMENT` (misaligned), the handle statuses.
 *
 * # Safety
 * `phase` must point to `n` readable floats.
 */
rsmt_status rsmt_set_phase(rsmt_character character,
                           const float *phase,
                           size_t n);

/**
 * Appends a frame that the engine animated (`n == pose_floats` floats, the character's
 * convention) to the character's history, and ends any transition: the character holds this
 * pose. Errors, with the character unchanged: `RSMT_STATUS_NULL_ARGUMENT`,
 * `RSMT_STATUS_WRONG_SIZE`, `RSMT_STATUS_NOT_FINITE`, `RSMT_STATUS_INVALID_ARGUMENT`
 * (misaligned), the handle statuses.
 *
 * # Safety
 * `pose` must point to `n` readable floats.
 */
rsmt_status rsmt_push_frame(rsmt_character character,
                            const float *pose,
                            size_t n);

/**
 * Advances the character one model frame (1 / fps seconds) and writes the pose into
 * `pose_out` (`n == pose_floats` floats, the character's convention) and the step's
 * `RSMT_FLAG_*` bits into `*flags` (may be NULL). A character without a transition holds its
 * last pose (`RSMT_FLAG_HOLDING`) and skips the networks. A steady-state step allocates nothing
 * in rsmt's own code.
 *
 * Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE`, `RSMT_STATUS_INVALID_ARGUMENT`
 * (misaligned, no style), the handle statuses, `RSMT_STATUS_BUSY`, `RSMT_STATUS_INFERENCE`.
 * On error `pose_out` and `*flags` are unchanged and the character has not advanced.
 *
 * # Safety
 * `pose_out` must point to `n` writable floats; `flags`, if not NULL, to a writable `uint32_t`.
 */
rsmt_status rsmt_step(rsmt_character character,
                      float *pose_out,
                      size_t n,
                      uint32_t *flags);

/**
 * Advances by `dt_seconds` of engine time (finite, >= 0): steps the model as many frames as
 * have elapsed (at most one second's worth per call; a longer gap is dropped) and writes the
 * pose interpolated between the last two model frames (positions lerp, rotations slerp), which
 * lags the newest model frame by up to one frame. `*flags` (may be NULL) gets the union of the
 * flags of the steps taken, or the current state when none was due. Mixing `rsmt_advance` and
 * `rsmt_step` on one character is allowed but `rsmt_step` does not update the interpolation.
 * Errors as `rsmt_step`, plus `RSMT_STATUS_NOT_FINITE` / `RSMT_STATUS_INVALID_ARGUMENT` for
 * `dt_seconds`; on error the outputs are unchanged. An error in the call's first model frame
 * leaves the character as it was; one in a later frame (when `dt_seconds` spans several)
 * keeps the frames stepped before it.
 *
 * # Safety
 * As `rsmt_step`.
 */
rsmt_status rsmt_advance(rsmt_character character,
                         float dt_seconds,
                         float *pose_out,
                         size_t n,
                         uint32_t *flags);

/**
 * The root's motion between the last two poses the character emitted (by `rsmt_step` or
 * `rsmt_advance`; a pushed frame resets it to none), in the character's convention:
 * `delta_pos` (3 floats, may be NULL) the world displacement of the root, engine units (metres;
 * centimetres for Unreal); `delta_rot` (4 floats x, y, z, w, may be NULL) the root's rotation
 * change, a turn about the up axis. Errors: the handle statuses, `RSMT_STATUS_INVALID_ARGUMENT`
 * (misaligned); the outputs are unchanged on error.
 *
 * # Safety
 * `delta_pos` and `delta_rot`, when not NULL, must point to 3 and 4 writable floats.
 */
rsmt_status rsmt_get_root_motion(rsmt_character character,
                                 float *delta_pos,
                                 float *delta_rot);

/**
 * Writes into `*frames` the model frames left in the current (or planned) transition: the
 * number of steps until the one flagged `RSMT_FLAG_ARRIVED`; 0 when holding. `*frames` is
 * unchanged on error.
 *
 * # Safety
 * `frames` must point to a writable `uint32_t`.
 */
rsmt_status rsmt_get_frames_left(rsmt_character character,
                                 uint32_t *frames);

/**
 * Writes the character's current pose (the newest model frame: what `rsmt_step` last wrote,
 * or the newest history pose before any step; not `rsmt_advance`'s interpolation) into
 * `pose_out` (`n` floats, the character's convention and layout) without stepping it.
 * Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE`, the handle statuses,
 * `RSMT_STATUS_BUSY`; `pose_out` is unchanged on error.
 *
 * # Safety
 * `pose_out` must point to `n` writable floats.
 */
rsmt_status rsmt_get_pose(rsmt_character character,
                          float *pose_out,
                          size_t n);

/**
 * Places the character: moves and turns its whole history rigidly so that its root stands at
 * `root_position` (3 floats) facing the heading of `root_rotation` (4 floats, x y z w; only its
 * turn about the up axis is used, its length does not matter), both in the character's
 * convention and units. Joint rotations are unchanged; root motion restarts from the new place.
 * Use it to spawn a character where it stands, or to teleport it. Refused with
 * `RSMT_STATUS_INVALID_ARGUMENT` during a transition or with a target pending (place it before
 * `rsmt_set_target`, or once it holds). Other errors: `RSMT_STATUS_NULL_ARGUMENT`,
 * `RSMT_STATUS_NOT_FINITE`, a zero `root_rotation` (`RSMT_STATUS_INVALID_ARGUMENT`), the handle
 * statuses, `RSMT_STATUS_BUSY`. On error the character is unchanged.
 *
 * # Safety
 * `root_position` must point to 3 readable floats, `root_rotation` to 4.
 */
rsmt_status rsmt_place_character(rsmt_character character,
                                 const float *root_position,
                                 const float *root_rotation);

/**
 * Writes the residual of the character's last arrival into `*arrival` (set
 * `arrival->struct_size = sizeof(rsmt_arrival)` first): what `RSMT_FLAG_ARRIVED` does not
 * promise. The networks aim at the target and the arrival step is their attempt; nothing snaps
 * the pose onto it, so check these numbers (or blend the last frames yourself) when a game needs
 * the exact target. The target a residual is measured against is the one planned: moved toward
 * the character when it was too far (`RSMT_FLAG_CLAMPED`). A saved state does not carry it.
 * Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE` (`struct_size`), the handle
 * statuses, `RSMT_STATUS_BUSY`; `*arrival` is unchanged on error.
 *
 * # Safety
 * `arrival` must point to a writable `rsmt_arrival` of `arrival->struct_size` bytes.
 */
rsmt_status rsmt_get_arrival(rsmt_character character,
                             struct rsmt_arrival *arrival);

/**
 * Does the work a new target costs now, on the calling thread: the `target` and `phase`
 * networks and the warm-up steps of a target set since the character's last step. Its next
 * step then costs a steady step, and its poses are the ones it would have had without this
 * call. Use it to move the re-plan off the game thread: `rsmt_set_target`, then this call on a
 * worker, then the next frame's step (see THREADING in the header). Does nothing when no target
 * is pending. Errors: no style (`RSMT_STATUS_INVALID_ARGUMENT`), the handle statuses,
 * `RSMT_STATUS_BUSY` (the character is in use on another thread), `RSMT_STATUS_INFERENCE`; on
 * error the target stays pending.
 */
rsmt_status rsmt_prepare_target(rsmt_character character);

/**
 * `rsmt_prepare_target` for `count` characters at once, batched as `rsmt_step_batch` batches
 * (one run of each network per group of characters of one model). Characters without a pending
 * target are left alone. Statuses and failures as `rsmt_step_batch`: `status_out` (may be NULL)
 * gets each character's status; when some fail the others are prepared and the call returns
 * `RSMT_STATUS_PARTIAL` (or the first failure's status when none was); a failed character's
 * target stays pending. `characters` may be NULL when `count` is 0.
 *
 * # Safety
 * `characters` must point to `count` readable handles; `status_out`, when not NULL, to `count`
 * writable entries.
 */
rsmt_status rsmt_prepare_batch(const rsmt_character *characters,
                               size_t count,
                               rsmt_status *status_out);

/**
 * Saves the whole character state (history, transition, style, noise stream, advance clock)
 * as a versioned blob, for rollback, replays and save games, using the two-call pattern:
 * `*needed` (may be NULL) always gets the blob's size in bytes. A size query (`buf` NULL,
 * `len` 0) returns `RSMT_STATUS_OK` and leaves `rsmt_last_error` alone; with a buffer smaller
 * than the blob the call returns `RSMT_STATUS_BUFFER_TOO_SMALL` and writes nothing into it. The blob restores only into a character of the same model
 * (`rsmt_restore_state`); the convention is not part of it.
 *
 * # Safety
 * `buf` must point to `len` writable bytes; `needed`, if not NULL, to a writable `size_t`.
 */
rsmt_status rsmt_save_state(rsmt_character character,
                            void *buf,
                            size_t len,
                            size_t *needed);

/**
 * Restores a blob of `rsmt_save_state` (`len` bytes at `buf`, only read during the call). A
 * blob of another model (`RSMT_STATUS_INVALID_ARGUMENT`), of another blob version
 * (`RSMT_STATUS_VERSION_MISMATCH`), or a damaged one (`RSMT_STATUS_INVALID_ARGUMENT`) leaves the
 * character unchanged. `RSMT_STATUS_NULL_ARGUMENT` if `buf` is NULL.
 *
 * # Safety
 * `buf` must point to `len` readable bytes.
 */
rsmt_status rsmt_restore_state(rsmt_character character,
                               const void *buf,
                               size_t len);

/**
 * Steps `count` characters one model frame each, as `rsmt_step` would one by one (equal
 * within 1e-5): characters of one model (and one style key length) run the networks
 * together, in the parts rsmt cuts the batch into (one run per part; a batch job runs the same
 * parts on other threads, see THREADING); holding characters skip them. Character `i`'s pose goes to
 * `poses_out + i * n_each` (its `pose_floats` floats, its own convention; `n_each` must be at
 * least the largest `pose_floats`, and floats past a character's pose are left alone), its
 * `RSMT_FLAG_*` bits to `flags_out[i]` and its status to `status_out[i]` (`flags_out` and
 * `status_out` may be NULL; each has `count` entries). `characters` may be NULL when `count`
 * is 0. A character may appear only once.
 *
 * Returns `RSMT_STATUS_OK` when every character stepped. When some fail (a stale handle, a
 * character busy on another thread, `n_each` too small, a failed network run for its part)
 * the others still step: the call returns `RSMT_STATUS_PARTIAL`, or the first failure's status
 * when none stepped, and a failed character's `status_out` entry says why, its `flags_out`
 * entry is 0, its pose floats are unchanged and it has not advanced. Argument errors of the
 * call itself (`RSMT_STATUS_NULL_ARGUMENT` for NULL `characters` or `poses_out`,
 * `RSMT_STATUS_INVALID_ARGUMENT` for misaligned arrays or sizes that overflow) write nothing.
 *
 * Threading: concurrent batches on different threads are fine when they share no character.
 *
 * # Safety
 * `characters` must point to `count` readable handles; `poses_out` to `count * n_each`
 * writable floats; `flags_out` and `status_out`, when not NULL, to `count` writable entries.
 */
rsmt_status rsmt_step_batch(const rsmt_character *characters,
                            size_t count,
                            float *poses_out,
                            size_t n_each,
                            uint32_t *flags_out,
                            rsmt_status *status_out);

/**
 * Advances `count` characters by `dt_seconds` of engine time (finite, >= 0), as `rsmt_advance`
 * would one by one: each character's clock adds the time at its model's fps, the characters
 * due a model frame step together in the parts `rsmt_step_batch` would cut them into (one
 * network run per part; a character due k frames takes part in k rounds of its part), and
 * each writes the pose interpolated between its last two model frames. At most one second of
 * model frames per character and call; a longer gap is dropped. The arguments and results are
 * `rsmt_step_batch`'s: character `i`'s pose goes to `poses_out + i * n_each` (its
 * `pose_floats` floats, its own convention; `n_each` at least the largest `pose_floats`,
 * floats past a character's pose left alone), its `RSMT_FLAG_*` bits to `flags_out[i]` (the
 * union of the flags of its steps, or its current state when none was due) and its status to
 * `status_out[i]` (`flags_out` and `status_out` may be NULL; each has `count` entries).
 * `characters` may be NULL when `count` is 0. A character may appear only once. Each
 * character has one clock, shared with `rsmt_advance`; `rsmt_step` does not update it.
 * (ABI 1.5)
 *
 * Returns `RSMT_STATUS_OK` when every character advanced. When some fail (a stale handle, a
 * character busy on another thread, `n_each` too small, a failed network run for its part)
 * the others still advance: the call returns `RSMT_STATUS_PARTIAL`, or the first failure's
 * status when none advanced, and a failed character's `status_out` entry says why, its
 * `flags_out` entry is 0 and its pose floats are unchanged; a failure in its first model
 * frame of the call leaves it as it was, one in a later frame keeps the frames stepped before
 * it. Argument errors of the call itself (`RSMT_STATUS_NOT_FINITE` or
 * `RSMT_STATUS_INVALID_ARGUMENT` for `dt_seconds`, checked first; `RSMT_STATUS_NULL_ARGUMENT`
 * for NULL `characters` or `poses_out`; `RSMT_STATUS_INVALID_ARGUMENT` for misaligned arrays
 * or sizes that overflow) write nothing and advance nothing.
 *
 * Threading: concurrent batches on different threads are fine when they share no character.
 * Determinism: when no character is due more than one frame, the model frames are the bits
 * `rsmt_step_batch` gives the characters due (in the order of `characters`); they are within
 * 1e-5 of `rsmt_advance`'s one by one. `rsmt_prepare_advance_job` gives the same bits.
 *
 * # Safety
 * As `rsmt_step_batch`.
 */
rsmt_status rsmt_advance_batch(const rsmt_character *characters,
                               size_t count,
                               float dt_seconds,
                               float *poses_out,
                               size_t n_each,
                               uint32_t *flags_out,
                               rsmt_status *status_out);

/**
 * Creates a batch job and returns its handle in `*out`: one batch step or advance at a time,
 * cut into parts that the host's worker threads run. Keep one per batch the game steps each
 * frame and reuse it: its parts' tract states and buffers are kept between frames, so a steady
 * frame allocates nothing in rsmt's own code. Destroy it with `rsmt_destroy_batch_job` (or
 * `rsmt_destroy_all`). `RSMT_STATUS_NULL_ARGUMENT` if `out` is NULL. (ABI 1.6)
 *
 * # Safety
 * `out` must point to a writable `rsmt_batch_job`.
 */
rsmt_status rsmt_create_batch_job(rsmt_batch_job *out);

/**
 * Destroys a batch job. The handle is invalid at once. A prepared job that is destroyed
 * releases its characters without writing anything: the parts that ran have stepped their
 * characters (their poses are lost), the others have not. A part running on another thread
 * meanwhile runs to its end; the job, and its hold on the characters, go when it returns. The
 * null handle (0) is accepted and ignored; a stale or foreign handle returns
 * `RSMT_STATUS_STALE_HANDLE`. (ABI 1.6)
 */
rsmt_status rsmt_destroy_batch_job(rsmt_batch_job job);

/**
 * Prepares one model frame for `count` characters, as `rsmt_step_batch` steps them (same
 * characters, same `n_each`): locks them (until `rsmt_finish_job`), cuts the batch into parts
 * and writes their number into `*parts_out`. Then call `rsmt_run_job_part(job, i)` once for
 * each `i` in `0 .. *parts_out`, from any threads, in any order, distinct parts at once, and
 * `rsmt_finish_job` when all have returned: its outputs are the bits `rsmt_step_batch` would
 * have written. The parts are rsmt's (see THREADING in the header): they depend on the batch
 * (its characters, their models, styles and what each must do), never on the threads, so
 * every run of the same calls gives the same bits. `*parts_out` may be 0 (no characters, or
 * none usable). `characters` may be NULL when `count` is 0. A character may appear only once.
 *
 * A character that cannot be stepped (a stale handle, busy on another thread, a duplicate, no
 * style, a pose larger than `n_each`) is not locked and is reported failed by
 * `rsmt_finish_job`, as `rsmt_step_batch` reports it. Errors of the call itself, with nothing
 * locked and the job unchanged: the job's handle statuses, `RSMT_STATUS_NULL_ARGUMENT` (NULL
 * `parts_out`, or NULL `characters` with `count` > 0), `RSMT_STATUS_INVALID_ARGUMENT`
 * (misaligned arrays, `count * n_each` overflows, the job is prepared and not finished),
 * `RSMT_STATUS_BUSY` (another thread is preparing or finishing the job, or its parts are
 * running). (ABI 1.6)
 *
 * # Safety
 * `characters` must point to `count` readable handles; `parts_out` to a writable `uint32_t`.
 */
rsmt_status rsmt_prepare_step_job(rsmt_batch_job job,
                                  const rsmt_character *characters,
                                  size_t count,
                                  size_t n_each,
                                  uint32_t *parts_out);

/**
 * Prepares an advance of `count` characters by `dt_seconds` of engine time (finite, >= 0), as
 * `rsmt_advance_batch` advances them: otherwise as `rsmt_prepare_step_job`. Each character's
 * clock takes the time here; the model frames it makes due are stepped in the character's
 * part, and `rsmt_finish_job` writes the interpolated poses, flags and statuses that
 * `rsmt_advance_batch` would have written. `RSMT_STATUS_NOT_FINITE` or
 * `RSMT_STATUS_INVALID_ARGUMENT` for `dt_seconds`, checked first. (ABI 1.6)
 *
 * # Safety
 * As `rsmt_prepare_step_job`.
 */
rsmt_status rsmt_prepare_advance_job(rsmt_batch_job job,
                                     const rsmt_character *characters,
                                     size_t count,
                                     float dt_seconds,
                                     size_t n_each,
                                     uint32_t *parts_out);

/**
 * Runs part `part` of the job's prepared batch on the calling thread (any thread; rsmt starts
 * none). Distinct parts of one job may run at once on different threads; the parts of
 * different jobs too, when the jobs share no character. Each part must run exactly once
 * between prepare and finish. A part owns its characters, tract states and buffers: parts
 * share only the immutable models and styles. Returns the part's status: a failed network run
 * fails the part's characters (reported again by `rsmt_finish_job`, and those characters have
 * not advanced). A panic inside the part is caught: `RSMT_STATUS_PANIC`, and its characters
 * are poisoned (`RSMT_STATUS_POISONED` from then on; destroy them). Misuse, with nothing run:
 * `RSMT_STATUS_INVALID_ARGUMENT` (the job is not prepared, `part` is not one of its parts, or
 * it already ran), `RSMT_STATUS_BUSY` (the part is running on another thread, or the job is
 * being prepared or finished), the job's handle statuses. (ABI 1.6)
 */
rsmt_status rsmt_run_job_part(rsmt_batch_job job,
                              uint32_t part);

/**
 * Ends the job's prepared batch once every part has run, and writes what `rsmt_step_batch` (or
 * `rsmt_advance_batch`) would have written for the characters and `n_each` given to prepare:
 * character `i`'s pose at `poses_out + i * n_each` (`count * n_each` floats; its
 * `pose_floats`, its convention; the floats past it and a failed character's are left alone),
 * its `RSMT_FLAG_*` bits at `flags_out[i]` (0 when it failed) and its status at
 * `status_out[i]` (`flags_out` and `status_out` may be NULL; `count` entries each). Then it
 * unlocks the characters, and the job may be prepared again. Returns `RSMT_STATUS_OK` when
 * every character stepped, `RSMT_STATUS_PARTIAL` when some did, the first failure's status
 * when none did, as the batch call does. `poses_out` may be NULL when `count` was 0.
 *
 * Misuse, with nothing written and the job still prepared (run the missing parts, or fix the
 * arguments, and call again): `RSMT_STATUS_INVALID_ARGUMENT` (the job is not prepared, a part
 * has not run, misaligned arrays), `RSMT_STATUS_NULL_ARGUMENT` (NULL `poses_out`),
 * `RSMT_STATUS_BUSY` (parts still running, or another thread is preparing or finishing the
 * job), the job's handle statuses. A character destroyed while the job held it is stepped and
 * written as the others, and freed here. (ABI 1.6)
 *
 * # Safety
 * `poses_out` must point to `count * n_each` writable floats; `flags_out` and `status_out`,
 * when not NULL, to `count` writable entries.
 */
rsmt_status rsmt_finish_job(rsmt_batch_job job,
                            float *poses_out,
                            uint32_t *flags_out,
                            rsmt_status *status_out);

/**
 * Fills `*options` with the defaults listed at each field of `rsmt_model_options`. Set
 * `options->struct_size = sizeof(rsmt_model_options)` first (it is kept).
 * `RSMT_STATUS_NULL_ARGUMENT` if `options` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing written)
 * for a bad `struct_size`.
 *
 * # Safety
 * `options` must point to a writable `rsmt_model_options` of `options->struct_size` bytes.
 */
rsmt_status rsmt_model_options_default(struct rsmt_model_options *options);

/**
 * Loads a `.rsmt` bundle file, validates it, builds and dry-runs its networks, and returns a
 * new model handle in `*out`. Takes tens to hundreds of milliseconds: call it off the game
 * thread. Destroy the model with `rsmt_destroy_model` (or `rsmt_destroy_all`).
 *
 * `path`: NUL-terminated; UTF-8 on Windows, bytes elsewhere. `*out` is unchanged on error.
 *
 * # Safety
 * `path` must be a NUL-terminated string; `out` must point to a writable `rsmt_model`.
 */
rsmt_status rsmt_load_model(const char *path,
                            rsmt_model *out);

/**
 * As `rsmt_load_model`, with `options` (ABI 1.3). `RSMT_STATUS_NULL_ARGUMENT` if `options`
 * is NULL, `RSMT_STATUS_WRONG_SIZE` for a bad `options->struct_size`,
 * `RSMT_STATUS_INVALID_ARGUMENT` for an unknown `options->weights`. `*out` is unchanged on
 * error.
 *
 * # Safety
 * As `rsmt_load_model`; `options` must point to a readable `rsmt_model_options`.
 */
rsmt_status rsmt_load_model_with_options(const char *path,
                                         const struct rsmt_model_options *options,
                                         rsmt_model *out);

/**
 * As `rsmt_load_model`, from `len` bytes in memory (copied; the buffer may be freed after the
 * call). `*out` is unchanged on error.
 *
 * # Safety
 * `bytes` must point to `len` readable bytes; `out` to a writable `rsmt_model`.
 */
rsmt_status rsmt_load_model_from_memory(const uint8_t *bytes,
                                        size_t len,
                                        rsmt_model *out);

/**
 * As `rsmt_load_model_from_memory`, with `options` (ABI 1.3; errors as
 * `rsmt_load_model_with_options`). `*out` is unchanged on error.
 *
 * # Safety
 * As `rsmt_load_model_from_memory`; `options` must point to a readable `rsmt_model_options`.
 */
rsmt_status rsmt_load_model_from_memory_with_options(const uint8_t *bytes,
                                                     size_t len,
                                                     const struct rsmt_model_options *options,
                                                     rsmt_model *out);

/**
 * Loads the model embedded in the library at build time (cargo feature `embed-default-model`,
 * on by default). Returns `RSMT_STATUS_UNSUPPORTED` when this build embeds none. `*out` is
 * unchanged on error.
 *
 * # Safety
 * `out` must point to a writable `rsmt_model`.
 */
rsmt_status rsmt_load_default_model(rsmt_model *out);

/**
 * As `rsmt_load_default_model`, with `options` (ABI 1.3; errors as
 * `rsmt_load_model_with_options`). `*out` is unchanged on error.
 *
 * # Safety
 * `options` must point to a readable `rsmt_model_options`; `out` to a writable `rsmt_model`.
 */
rsmt_status rsmt_load_default_model_with_options(const struct rsmt_model_options *options,
                                                 rsmt_model *out);

/**
 * Destroys a model handle. The handle is invalid at once; the model's memory is freed when
 * the last style or character made from it is destroyed too. The null handle (0) is accepted
 * and ignored; a stale or foreign handle returns `RSMT_STATUS_STALE_HANDLE`.
 */
rsmt_status rsmt_destroy_model(rsmt_model model);

/**
 * Fills `*info` with facts about `model` (set `info->struct_size` first). `*info` is unchanged on error.
 *
 * # Safety
 * `info` must point to a writable `rsmt_model_info` of `info->struct_size` bytes.
 */
rsmt_status rsmt_get_model_info(rsmt_model model,
                                struct rsmt_model_info *info);

/**
 * Copies the name of joint `index` (bundle order, 0 <= index < joint_count) into `buf`:
 * UTF-8, NUL-terminated, two-call pattern (`*needed` gets the size with the NUL;
 * `RSMT_STATUS_BUFFER_TOO_SMALL` if `len` is smaller; `buf` may be NULL when `len` is 0).
 *
 * # Safety
 * `buf` must point to `len` writable bytes; `needed`, if not NULL, to a writable `size_t`.
 */
rsmt_status rsmt_get_model_joint_name(rsmt_model model,
                                      uint32_t index,
                                      char *buf,
                                      size_t len,
                                      size_t *needed);

/**
 * Copies the name of built-in style `index` (display order, 0 <= index < style_count); as
 * `rsmt_get_model_joint_name`.
 *
 * # Safety
 * As `rsmt_get_model_joint_name`.
 */
rsmt_status rsmt_get_model_style_name(rsmt_model model,
                                      uint32_t index,
                                      char *buf,
                                      size_t len,
                                      size_t *needed);

/**
 * Copies the name of built-in start clip `index` (0 <= index < start_count); as
 * `rsmt_get_model_joint_name`.
 *
 * # Safety
 * As `rsmt_get_model_joint_name`.
 */
rsmt_status rsmt_get_model_start_name(rsmt_model model,
                                      uint32_t index,
                                      char *buf,
                                      size_t len,
                                      size_t *needed);

/**
 * Copies the model's short name (manifest `name`); as `rsmt_get_model_joint_name`.
 *
 * # Safety
 * As `rsmt_get_model_joint_name`.
 */
rsmt_status rsmt_get_model_name(rsmt_model model,
                                char *buf,
                                size_t len,
                                size_t *needed);

/**
 * Copies the model's licence text (what its weights, styles and clips may be used for); as
 * `rsmt_get_model_joint_name`.
 *
 * # Safety
 * As `rsmt_get_model_joint_name`.
 */
rsmt_status rsmt_get_model_licence(rsmt_model model,
                                   char *buf,
                                   size_t len,
                                   size_t *needed);

/**
 * Copies the parent index of every joint into `parents` (`count` >= joint_count entries;
 * `parents[0] = -1`, otherwise `0 <= parents[j] < j`). With a smaller `count` returns
 * `RSMT_STATUS_BUFFER_TOO_SMALL` and writes nothing. `*needed` (may be NULL) gets joint_count.
 *
 * # Safety
 * `parents` must point to `count` writable `int32_t`; `needed`, if not NULL, to a `size_t`.
 */
rsmt_status rsmt_get_model_joint_parents(rsmt_model model,
                                         int32_t *parents,
                                         size_t count,
                                         size_t *needed);

/**
 * Copies every joint's rest offset from its parent into `offsets` (`count` >= 3 * joint_count
 * floats, x y z per joint, bundle order) in `convention`'s axes and units: with
 * `rsmt_get_model_joint_parents` and the names, the model's skeleton, for forward kinematics, foot
 * IK or debug drawing. Offset 0 is the hips' rest position above the root. With a smaller
 * `count` returns `RSMT_STATUS_BUFFER_TOO_SMALL` and writes nothing (a size query with
 * `offsets` NULL and `count` 0 returns `RSMT_STATUS_OK`); `*needed` (may be NULL) gets
 * 3 * joint_count. `RSMT_STATUS_INVALID_ARGUMENT` for an unknown convention.
 *
 * # Safety
 * `offsets` must point to `count` writable floats; `needed`, if not NULL, to a `size_t`.
 */
rsmt_status rsmt_get_model_joint_offsets(rsmt_model model,
                                         uint32_t convention,
                                         float *offsets,
                                         size_t count,
                                         size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_joint_name`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_joint_name`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_joint_name in ABI 1.5")
rsmt_status rsmt_model_joint_name(rsmt_model model,
                                  uint32_t index,
                                  char *buf,
                                  size_t len,
                                  size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_style_name`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_style_name`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_style_name in ABI 1.5")
rsmt_status rsmt_model_style_name(rsmt_model model,
                                  uint32_t index,
                                  char *buf,
                                  size_t len,
                                  size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_start_name`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_start_name`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_start_name in ABI 1.5")
rsmt_status rsmt_model_start_name(rsmt_model model,
                                  uint32_t index,
                                  char *buf,
                                  size_t len,
                                  size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_name`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_name`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_name in ABI 1.5")
rsmt_status rsmt_model_name(rsmt_model model,
                            char *buf,
                            size_t len,
                            size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_licence`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_licence`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_licence in ABI 1.5")
rsmt_status rsmt_model_licence(rsmt_model model,
                               char *buf,
                               size_t len,
                               size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_joint_parents`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_joint_parents`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_joint_parents in ABI 1.5")
rsmt_status rsmt_model_joint_parents(rsmt_model model,
                                     int32_t *parents,
                                     size_t count,
                                     size_t *needed);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_model_joint_offsets`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_model_joint_offsets`.
 */
RSMT_DEPRECATED("renamed rsmt_get_model_joint_offsets in ABI 1.5")
rsmt_status rsmt_model_joint_offsets(rsmt_model model,
                                     uint32_t convention,
                                     float *offsets,
                                     size_t count,
                                     size_t *needed);

/**
 * Fills `*desc` with the defaults listed at each field of `rsmt_rig_desc`. Set
 * `desc->struct_size = sizeof(rsmt_rig_desc)` first (it is kept). `RSMT_STATUS_NULL_ARGUMENT`
 * if `desc` is NULL, `RSMT_STATUS_WRONG_SIZE` (nothing written) for a bad `struct_size`.
 *
 * # Safety
 * `desc` must point to a writable `rsmt_rig_desc` of `desc->struct_size` bytes.
 */
rsmt_status rsmt_rig_desc_default(struct rsmt_rig_desc *desc);

/**
 * Matches the rig `desc` to `model`'s joints (see `rsmt_rig_desc`) and returns a new retarget
 * handle in `*out`: immutable, shareable by any number of characters of `model`
 * (`rsmt_character_desc.retarget`) and usable from any thread. Takes microseconds. Destroy it
 * with `rsmt_destroy_retarget`; characters using it keep it alive.
 *
 * Errors, `*out` unchanged: `RSMT_STATUS_NULL_ARGUMENT` (`desc`, `out` or an array NULL),
 * `RSMT_STATUS_WRONG_SIZE` (`struct_size`), `RSMT_STATUS_INVALID_ARGUMENT` (no bones, a name
 * empty, repeated or not UTF-8, a parent out of range or a cycle, a rest rotation not of unit
 * length, an unknown convention, a pair naming an unknown or already paired joint or bone, the
 * model's hips unmatched, a matched bone above the rig's hips, a bad scale, no scale given
 * for a rig whose hips are not above its root, or an unknown `reference`), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite
 * rest value or scale), the handle statuses for `model`. `rsmt_last_error` names the bone.
 *
 * # Safety
 * `desc` must point to a readable `rsmt_rig_desc` whose arrays hold what its fields say;
 * `out` to a writable `rsmt_retarget`.
 */
rsmt_status rsmt_create_retarget(rsmt_model model,
                                 const struct rsmt_rig_desc *desc,
                                 rsmt_retarget *out);

/**
 * Destroys a retarget handle. Characters created with it keep using it. The null handle (0)
 * is accepted and ignored; a stale or foreign handle returns `RSMT_STATUS_STALE_HANDLE`.
 */
rsmt_status rsmt_destroy_retarget(rsmt_retarget retarget);

/**
 * Writes facts about `retarget` into `*info` (at most `info->struct_size` bytes; set it to
 * `sizeof(rsmt_retarget_info)` first). `RSMT_STATUS_WRONG_SIZE` for a smaller `struct_size`;
 * `*info` is unchanged on error.
 *
 * # Safety
 * `info` must point to a writable `rsmt_retarget_info` of `info->struct_size` bytes.
 */
rsmt_status rsmt_get_retarget_info(rsmt_retarget retarget,
                                   struct rsmt_retarget_info *info);

/**
 * Writes into `*joint` the model joint that drives rig bone `bone` (an index into the model's
 * joints, `rsmt_get_model_joint_name`), or -1 when the bone keeps its rest pose.
 * `RSMT_STATUS_INVALID_ARGUMENT` for a bone out of range; `*joint` is unchanged on error.
 *
 * # Safety
 * `joint` must point to a writable `int32_t`.
 */
rsmt_status rsmt_get_retarget_bone_joint(rsmt_retarget retarget,
                                         uint32_t bone,
                                         int32_t *joint);

/**
 * Deprecated (ABI 1.5): the old name of `rsmt_get_retarget_bone_joint`, kept until ABI 2.
 *
 * # Safety
 * As `rsmt_get_retarget_bone_joint`.
 */
RSMT_DEPRECATED("renamed rsmt_get_retarget_bone_joint in ABI 1.5")
rsmt_status rsmt_retarget_bone_joint(rsmt_retarget retarget,
                                     uint32_t bone,
                                     int32_t *joint);

/**
 * Converts one model pose (`n` floats: the model's `pose_floats`) into a rig pose (`m` floats:
 * `rsmt_retarget_info.pose_floats`), both in `convention` (`RSMT_CONVENTION_*`): what a
 * character with this retarget emits. For offline tools; characters do it themselves.
 * Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE` (`n`, `m`),
 * `RSMT_STATUS_NOT_FINITE`, `RSMT_STATUS_INVALID_ARGUMENT` (convention, misaligned), the
 * handle statuses; `rig_pose_out` is unchanged on error.
 *
 * # Safety
 * `model_pose` must point to `n` readable floats, `rig_pose_out` to `m` writable ones.
 */
rsmt_status rsmt_retarget_to_rig(rsmt_retarget retarget,
                                 uint32_t convention,
                                 const float *model_pose,
                                 size_t n,
                                 float *rig_pose_out,
                                 size_t m);

/**
 * Converts one rig pose (`m` floats) into a model pose (`n` floats), both in `convention`:
 * what a character with this retarget does with the poses it is given. Model joints without a
 * rig bone get their rest (identity) rotation. Errors as `rsmt_retarget_to_rig`.
 *
 * # Safety
 * `rig_pose` must point to `m` readable floats, `model_pose_out` to `n` writable ones.
 */
rsmt_status rsmt_retarget_from_rig(rsmt_retarget retarget,
                                   uint32_t convention,
                                   const float *rig_pose,
                                   size_t m,
                                   float *model_pose_out,
                                   size_t n);

/**
 * Converts one pose (`n` floats: `10 + 4 * k` for a skeleton of k joints, bundle.md's pose
 * layout) from convention `from` into convention `to` (`RSMT_CONVENTION_*`): positions change
 * axes and units, rotations change axes and handedness; joint order and rest poses are
 * untouched (`rsmt_retarget_to_rig` maps between skeletons). `pose` and `pose_out` may be the
 * same buffer. Errors: `RSMT_STATUS_NULL_ARGUMENT`, `RSMT_STATUS_WRONG_SIZE` (`n` not
 * `10 + 4 * k`), `RSMT_STATUS_INVALID_ARGUMENT` (an unknown convention, misaligned),
 * `RSMT_STATUS_NOT_FINITE`; `pose_out` is unchanged on error.
 *
 * # Safety
 * `pose` must point to `n` readable floats and `pose_out` to `n` writable ones.
 */
rsmt_status rsmt_convert_pose(uint32_t from,
                              uint32_t to,
                              const float *pose,
                              float *pose_out,
                              size_t n);

/**
 * Returns a static, NUL-terminated English description of `status` (any `rsmt_status` value;
 * unknown numbers give "unknown status"). Never NULL; the string lives for the whole process
 * and must not be freed.
 */
const char *rsmt_status_string(uint32_t status);

/**
 * Copies the detailed message of the most recent failing `rsmt_*` call **on this thread** into
 * `buf`, UTF-8, NUL-terminated (two-call pattern). The message is kept until the next failure on
 * the same thread; successful calls and this function itself leave it unchanged. It is "" when
 * no call has failed yet.
 *
 * - `needed` (may be NULL): receives the bytes the whole message needs, NUL included.
 * - `buf` may be NULL only when `len` is 0 (a size query).
 * - Returns `RSMT_STATUS_OK` when the message fits; `RSMT_STATUS_BUFFER_TOO_SMALL` when it does
 *   not, after writing as much as fits (cut at a UTF-8 boundary) and a NUL when `len > 0`;
 *   `RSMT_STATUS_NULL_ARGUMENT` when `buf` is NULL and `len > 0`.
 *
 * # Safety
 * `buf` must point to `len` writable bytes; `needed`, when not NULL, to a writable `size_t`.
 */
rsmt_status rsmt_last_error(char *buf,
                            size_t len,
                            size_t *needed);

/**
 * Encodes a clip into a new style of `model` (runs the model's style encoder once: about a
 * millisecond for small models, more for big ones; call it off the game thread) and returns
 * its handle in `*out`. The style is immutable and may be attached to any number of
 * characters of this model, from any thread (`rsmt_set_style`). The clip is only read during
 * the call. Destroy the handle with `rsmt_destroy_style`; characters using the style keep it
 * alive.
 *
 * Errors: `RSMT_STATUS_NULL_ARGUMENT` (`clip`, `clip->poses` or `out` NULL),
 * `RSMT_STATUS_WRONG_SIZE` (`clip->struct_size`, or `clip->pose_floats` not the model's),
 * `RSMT_STATUS_INVALID_ARGUMENT` (too few or too many frames, fps <= 0, unknown convention,
 * misaligned pointers), `RSMT_STATUS_NOT_FINITE` (a NaN or infinite pose value or fps), the
 * handle statuses for `model`, `RSMT_STATUS_INFERENCE`. `*out` is unchanged on error.
 *
 * # Safety
 * `clip` must point to a readable `rsmt_clip_view` (see its fields); `out` to a writable
 * `rsmt_style`.
 */
rsmt_status rsmt_create_style(rsmt_model model,
                              const struct rsmt_clip_view *clip,
                              rsmt_style *out);

/**
 * Returns in `*out` a new handle to the built-in style `name` of `model` (the names are listed
 * by `rsmt_get_model_style_name`). Every call gives a new handle to the same shared, immutable
 * style; destroy each with `rsmt_destroy_style`.
 *
 * `name`: NUL-terminated UTF-8, never NULL. An unknown name returns
 * `RSMT_STATUS_INVALID_ARGUMENT`, and `rsmt_last_error` then lists the model's style names.
 * `*out` is unchanged on error.
 *
 * # Safety
 * `name` must be a NUL-terminated string; `out` must point to a writable `rsmt_style`.
 */
rsmt_status rsmt_get_builtin_style(rsmt_model model,
                                   const char *name,
                                   rsmt_style *out);

/**
 * Destroys a style handle. The handle is invalid at once; characters that use the style keep
 * it until they get another one or are destroyed. The null handle (0) is accepted and
 * ignored; a stale or foreign handle returns `RSMT_STATUS_STALE_HANDLE`, a model or character
 * handle `RSMT_STATUS_WRONG_HANDLE_KIND`.
 */
rsmt_status rsmt_destroy_style(rsmt_style style);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* RSMT_H */
