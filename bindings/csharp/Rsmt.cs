// Rsmt.cs: C# bindings of the rsmt C API (include/rsmt.h), hand-written.
//
// Two layers:
//   * Rsmt.NativeMethods: one [DllImport] per function of include/rsmt.h, same names, same
//     parameters (raw pointers, size_t as UIntPtr, handles as ulong), Cdecl, every #define of
//     the header as a constant, and the header's structs (CharacterDesc, ClipView, TargetDesc,
//     ModelInfo, ModelOptions, RigDesc, RetargetInfo, Arrival) with the same layout.
//     tests/native/csharp_binding.rs checks all of it against the header, and the layouts against the
//     C compiler's.
//   * Idiomatic wrappers: Model, Style, Character, Retarget, BatchJob (IDisposable, with
//     finalizers), Rig, BatchStepper, RsmtException; Library holds the library-wide calls (AbiVersion,
//     ConvertPose, DestroyAll, ...). Buffers are Span<float> / ReadOnlySpan<float> (float[] converts
//     implicitly); an empty span is passed as NULL.
//
// Build: needs unsafe code (mcs -unsafe / "Allow unsafe code" in Unity) and Span<T> (C# 7.2:
// mono 6.x, Unity 2021.2+, .NET Core 2.1+, Godot .NET). Library: "rsmt" (librsmt.so,
// librsmt.dylib, rsmt.dll); "__Internal" on iOS, where the static library is linked into the
// player.
//
// Units and layouts as the header: one step is one model frame (1 / ModelInfo.Fps s); durations
// in seconds; lengths in metres (centimetres for Unreal-convention characters); a pose is
// 10 + 4*J floats (ModelInfo.PoseFloats): root position (3), root rotation quaternion x y z w
// (4), hips position relative to the root (3), then one local rotation quaternion per joint.
// Arrays of poses are frame-major.
//
// Threading: models and styles may be shared by any thread; different characters may be used
// from different threads at once; one character must not be used by two threads at once.
// BatchJob.RunPart runs one part of a batch on any thread, distinct parts at once.
// Error messages are per thread, and RsmtException captures the message on the failing thread.
//
// Finalizers run on the runtime's finalizer thread, at any time. A NativeHandle's finalizer does
// one thing there: the destroy call of its handle (rsmt_destroy_model / _style / _character /
// _retarget / _batch_job), status ignored. include/rsmt.h allows it: "Every function may be called from any
// thread", and of rsmt_destroy_character, "The handle is invalid at once (a call running on
// another thread finishes first)"; each destroy takes the write lock of its handle registry
// (src/ffi/handles.rs), and the object lives on while a character or a batch in flight holds it.
// It touches no managed state but the object's own id and never calls back into engine code.
// The one call it must not overlap, rsmt_destroy_all ("Must not run concurrently with other
// calls that use those handles"), is kept apart by a lock that Library.DestroyAll and the
// finalizers share.
//
// C# 7.2 only (mcs -langversion:7.2): no `using` declarations, nullable references or other C# 8
// features, no pattern-based `fixed` over spans (fixed on MemoryMarshal.GetReference instead).

using System;
using System.Collections.Generic;
using System.Runtime.InteropServices;
using System.Text;
using System.Threading;

namespace Rsmt
{
    /// <summary>The result of every rsmt_* call that can fail (rsmt_status, 32-bit).</summary>
    public enum Status : uint
    {
        Ok = 0,
        NullArgument = 100,
        InvalidArgument = 101,
        NotFinite = 102,
        BufferTooSmall = 103,
        WrongSize = 104,
        StaleHandle = 200,
        WrongHandleKind = 201,
        NullHandle = 202,
        VersionMismatch = 300,
        BundleFormat = 301,
        BundleContract = 302,
        SkeletonMismatch = 303,
        Io = 304,
        Inference = 400,
        Partial = 401,
        Busy = 402,
        Unsupported = 500,
        Panic = 900,
        Poisoned = 901,
        Force32 = 2147483647,
    }

    /// <summary>Bits of a step's flags (RSMT_FLAG_*).</summary>
    [Flags]
    public enum StepFlags : uint
    {
        None = 0,
        /// <summary>Part of a transition that has not reached its last frame.</summary>
        InTransition = 1,
        /// <summary>The transition's last frame (the network's attempt at the target).</summary>
        Arrived = 2,
        /// <summary>The requested duration was outside the model's range and was clamped.</summary>
        Clamped = 4,
        /// <summary>No transition; the character holds its last frame.</summary>
        Holding = 8,
        /// <summary>
        /// Some joint's rotation is farther from the model's training rotations than any
        /// training frame, by over 15 degrees: the pose may be broken. Only models whose bundle
        /// records the range raise it (ModelInfo.HasPoseRange). ABI 1.4.
        /// </summary>
        OutOfRange = 16,
    }

    /// <summary>
    /// How a model holds its weight matrices in memory (RSMT_WEIGHTS_*). F16 and Bf16 halve the
    /// weight memory and the bytes a step reads; joints drift from F32's by under 1 cm over 40
    /// frames. ABI 1.3.
    /// </summary>
    public enum Weights : uint
    {
        /// <summary>The default: the reference path.</summary>
        F32 = 0,
        F16 = 1,
        Bf16 = 2,
    }

    /// <summary>Coordinate convention of a character's poses (RSMT_CONVENTION_*).</summary>
    /// <summary>
    /// The model posture a rig's rest pose is matched against (rsmt_rig_desc.reference): it
    /// sets each bone's roll about its own axis, which joint positions cannot show.
    /// </summary>
    public enum Reference : uint
    {
        /// <summary>Whichever of the two is nearer the rig's rest pose.</summary>
        Auto = 0,
        /// <summary>The model standing: for rigs resting in a T- or A-pose, as engines import humanoids.</summary>
        Upright = 1,
        /// <summary>The model skeleton's rest pose: for rigs built from the model's own skeleton.</summary>
        ModelRest = 2,
    }

    public enum Convention : uint
    {
        /// <summary>Right-handed, +Y up, +Z the character's front, +X its left, metres.</summary>
        Native = 0,
        /// <summary>Left-handed, +Y up, +Z front, +X right, metres.</summary>
        Unity = 1,
        /// <summary>Actor space: left-handed, +Z up, +X front, +Y right, centimetres.</summary>
        Unreal = 2,
        /// <summary>The native axes and units.</summary>
        Godot = 3,
    }

    /// <summary>rsmt_character_desc. Set StructSize, call rsmt_character_desc_default.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public unsafe struct CharacterDesc
    {
        public uint StructSize;
        public uint Convention;
        /// <summary>const char*: NUL-terminated UTF-8 start clip name, or null.</summary>
        public byte* StartName;
        /// <summary>const float*: HistoryFrames * PoseFloats floats, or null.</summary>
        public float* History;
        public uint HistoryFrames;
        public uint PoseFloats;
        public ulong Seed;
        /// <summary>rsmt_style: 0 picks the model's first built-in style.</summary>
        public ulong Style;
        public float NoiseScale;
        /// <summary>rsmt_retarget: every pose of the character is a rig pose (0: model joints). ABI 1.1.</summary>
        public ulong Retarget;
    }

    /// <summary>rsmt_clip_view: a borrowed clip of Frames poses at Fps.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public unsafe struct ClipView
    {
        public uint StructSize;
        public uint Frames;
        public uint PoseFloats;
        public float Fps;
        /// <summary>const float*: Frames * PoseFloats floats.</summary>
        public float* Poses;
        public uint Convention;
        /// <summary>rsmt_retarget: the poses are rig poses of this map (0: model joints). ABI 1.1.</summary>
        public ulong Retarget;
    }

    /// <summary>rsmt_rig_desc: a user rig to retarget onto. Set StructSize, call rsmt_rig_desc_default.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public unsafe struct RigDesc
    {
        public uint StructSize;
        /// <summary>Convention of the rest transforms (RSMT_CONVENTION_*).</summary>
        public uint Convention;
        public uint BoneCount;
        public uint PairCount;
        /// <summary>const char* const*: BoneCount NUL-terminated UTF-8 names.</summary>
        public byte** BoneNames;
        /// <summary>const int32_t*: BoneCount parents, -1 for a bone without a parent.</summary>
        public int* Parents;
        /// <summary>const float*: 4 * BoneCount rest local rotations, x y z w.</summary>
        public float* RestRotations;
        /// <summary>const float*: 3 * BoneCount rest local positions, engine units.</summary>
        public float* RestOffsets;
        /// <summary>const char* const*: 2 * PairCount names, model joint then rig bone, or null.</summary>
        public byte** Pairs;
        /// <summary>Rig lengths per model length; 0 derives it from the hip heights.</summary>
        public float Scale;
        /// <summary>Ignored (the ABI 1.1 layout's padding).</summary>
        public uint Reserved;
        /// <summary>The model posture the rest pose is matched against (RSMT_REFERENCE_*).</summary>
        public uint Reference;
    }

    /// <summary>rsmt_retarget_info: facts about a retarget map.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public struct RetargetInfo
    {
        public uint StructSize;
        public uint BoneCount;
        /// <summary>Floats per rig pose, 10 + 4*BoneCount.</summary>
        public uint PoseFloats;
        public uint MatchedBones;
        public uint HipsBone;
        public float Scale;
        /// <summary>The reference in use: RSMT_REFERENCE_UPRIGHT or RSMT_REFERENCE_MODEL_REST.</summary>
        public uint Reference;
    }

    /// <summary>rsmt_target_desc. Set StructSize, call rsmt_target_desc_default.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public unsafe struct TargetDesc
    {
        public uint StructSize;
        public uint Flags;
        public uint PoseFloats;
        public float Seconds;
        /// <summary>const float*: the pose to arrive at.</summary>
        public float* Target;
        /// <summary>const float*: the pose one model frame before it, or null.</summary>
        public float* TargetPrev;
        /// <summary>Engine units per second; read with RSMT_TARGET_USE_ROOT_VELOCITY.</summary>
        public fixed float RootVelocity[3];
    }

    /// <summary>rsmt_model_info: facts about a model.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public struct ModelInfo
    {
        public uint StructSize;
        /// <summary>Joints J.</summary>
        public uint JointCount;
        public uint PosJointCount;
        /// <summary>Floats per pose, 10 + 4*J.</summary>
        public uint PoseFloats;
        /// <summary>Model frames per second; one step is one model frame.</summary>
        public float Fps;
        public uint MinDurationFrames;
        public uint MaxDurationFrames;
        public uint MinStyleClipFrames;
        public uint MaxStyleClipFrames;
        public uint StyleCount;
        public uint StartCount;
        public uint MinStartFrames;
        public uint PhaseChannels;
        public uint HasPae;
        /// <summary>RSMT_WEIGHTS_*: how the model holds its weight matrices. ABI 1.3.</summary>
        public uint Weights;
        /// <summary>The bundle's format version (docs/bundle.md): 1 or 2. ABI 1.4.</summary>
        public uint BundleFormat;
        /// <summary>1 when every tensor matched its SHA-256 digest at load (format 2), else 0. ABI 1.4.</summary>
        public uint Verified;
        /// <summary>1 when the bundle records its training rotations, so steps can raise OutOfRange. ABI 1.4.</summary>
        public uint HasPoseRange;
    }

    /// <summary>
    /// rsmt_arrival: how far a transition's last pose ended from its target (ABI 1.4). Set
    /// StructSize, call rsmt_get_arrival; Character.GetArrival wraps it.
    /// </summary>
    [StructLayout(LayoutKind.Sequential)]
    public struct Arrival
    {
        public uint StructSize;
        /// <summary>1 when the character has arrived since its last target (the fields below describe that arrival), else 0.</summary>
        public uint Arrived;
        /// <summary>Distance between the arrival pose's root and the target's, metres (whatever the convention).</summary>
        public float RootDistance;
        /// <summary>Angle between their root headings about the up axis, radians in [0, π].</summary>
        public float FacingError;
        /// <summary>The largest angle between a joint's local rotation and the target's, radians in [0, π].</summary>
        public float MaxJointAngle;
        /// <summary>That joint (model joint order).</summary>
        public uint Joint;
    }

    /// <summary>rsmt_model_options (ABI 1.3). Set StructSize, call rsmt_model_options_default.</summary>
    [StructLayout(LayoutKind.Sequential)]
    public struct ModelOptions
    {
        public uint StructSize;
        /// <summary>RSMT_WEIGHTS_*.</summary>
        public uint Weights;
    }

    /// <summary>
    /// The C API, one to one. Pointers are raw; the caller pins (fixed) what it passes. Handles
    /// are ulong, size_t is UIntPtr, const char* inputs are NUL-terminated UTF-8 bytes.
    /// </summary>
    public static unsafe class NativeMethods
    {
#if UNITY_IOS && !UNITY_EDITOR
        public const string Lib = "__Internal";
#else
        public const string Lib = "rsmt";
#endif

        public const uint RSMT_ABI_VERSION_MAJOR = 1;
        public const uint RSMT_ABI_VERSION_MINOR = 6;
        public const uint RSMT_ABI_VERSION = 65542;
        public const uint RSMT_FLAG_IN_TRANSITION = 1;
        public const uint RSMT_FLAG_ARRIVED = 2;
        public const uint RSMT_FLAG_CLAMPED = 4;
        public const uint RSMT_FLAG_HOLDING = 8;
        public const uint RSMT_FLAG_OUT_OF_RANGE = 16;
        public const uint RSMT_CONVENTION_NATIVE = 0;
        public const uint RSMT_CONVENTION_UNITY = 1;
        public const uint RSMT_CONVENTION_UNREAL = 2;
        public const uint RSMT_CONVENTION_GODOT = 3;
        public const uint RSMT_REFERENCE_AUTO = 0;
        public const uint RSMT_REFERENCE_UPRIGHT = 1;
        public const uint RSMT_REFERENCE_MODEL_REST = 2;
        public const uint RSMT_TARGET_USE_ROOT_VELOCITY = 1;
        public const uint RSMT_WEIGHTS_F32 = 0;
        public const uint RSMT_WEIGHTS_F16 = 1;
        public const uint RSMT_WEIGHTS_BF16 = 2;

        // Library
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern uint rsmt_abi_version();
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern IntPtr rsmt_version_string();
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_destroy_all();
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern IntPtr rsmt_status_string(uint status);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_last_error(byte* buf, UIntPtr len, UIntPtr* needed);

        // Models
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_load_model(byte* path, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_load_model_from_memory(byte* bytes, UIntPtr len, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_load_default_model(ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_model_options_default(ModelOptions* options);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_load_model_with_options(byte* path, ModelOptions* options, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_load_model_from_memory_with_options(byte* bytes, UIntPtr len, ModelOptions* options, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_load_default_model_with_options(ModelOptions* options, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_destroy_model(ulong model);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_info(ulong model, ModelInfo* info);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_joint_name(ulong model, uint index, byte* buf, UIntPtr len, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_style_name(ulong model, uint index, byte* buf, UIntPtr len, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_start_name(ulong model, uint index, byte* buf, UIntPtr len, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_name(ulong model, byte* buf, UIntPtr len, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_licence(ulong model, byte* buf, UIntPtr len, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_joint_parents(ulong model, int* parents, UIntPtr count, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_model_joint_offsets(ulong model, uint convention, float* offsets, UIntPtr count, UIntPtr* needed);

        // Styles
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_create_style(ulong model, ClipView* clip, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_builtin_style(ulong model, byte* name, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_destroy_style(ulong style);

        // Characters
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_character_desc_default(CharacterDesc* desc);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_create_character(ulong model, CharacterDesc* desc, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_destroy_character(ulong character);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_set_style(ulong character, ulong style);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_set_style_clip(ulong character, ClipView* clip);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_target_desc_default(TargetDesc* desc);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_set_target(ulong character, TargetDesc* desc);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_set_phase(ulong character, float* phase, UIntPtr n);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_push_frame(ulong character, float* pose, UIntPtr n);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_step(ulong character, float* pose_out, UIntPtr n, uint* flags);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_advance(ulong character, float dt_seconds, float* pose_out, UIntPtr n, uint* flags);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_root_motion(ulong character, float* delta_pos, float* delta_rot);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_frames_left(ulong character, uint* frames);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_pose(ulong character, float* pose_out, UIntPtr n);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_place_character(ulong character, float* root_position, float* root_rotation);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_arrival(ulong character, Arrival* arrival);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_prepare_target(ulong character);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_prepare_batch(ulong* characters, UIntPtr count, Status* status_out);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_save_state(ulong character, void* buf, UIntPtr len, UIntPtr* needed);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_restore_state(ulong character, void* buf, UIntPtr len);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_step_batch(ulong* characters, UIntPtr count, float* poses_out, UIntPtr n_each, uint* flags_out, Status* status_out);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_advance_batch(ulong* characters, UIntPtr count, float dt_seconds, float* poses_out, UIntPtr n_each, uint* flags_out, Status* status_out);

        // Batch jobs (ABI 1.6)
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_create_batch_job(ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_destroy_batch_job(ulong job);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_prepare_step_job(ulong job, ulong* characters, UIntPtr count, UIntPtr n_each, uint* parts_out);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_prepare_advance_job(ulong job, ulong* characters, UIntPtr count, float dt_seconds, UIntPtr n_each, uint* parts_out);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_run_job_part(ulong job, uint part);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_finish_job(ulong job, float* poses_out, uint* flags_out, Status* status_out);

        // Retargeting
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_rig_desc_default(RigDesc* desc);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_create_retarget(ulong model, RigDesc* desc, ulong* result);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_destroy_retarget(ulong retarget);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_retarget_info(ulong retarget, RetargetInfo* info);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_get_retarget_bone_joint(ulong retarget, uint bone, int* joint);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_retarget_to_rig(ulong retarget, uint convention, float* model_pose, UIntPtr n, float* rig_pose_out, UIntPtr m);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_retarget_from_rig(ulong retarget, uint convention, float* rig_pose, UIntPtr m, float* model_pose_out, UIntPtr n);
        [DllImport(Lib, CallingConvention = CallingConvention.Cdecl, ExactSpelling = true)]
        public static extern Status rsmt_convert_pose(uint from, uint to, float* pose, float* pose_out, UIntPtr n);
    }

    /// <summary>
    /// A failed rsmt call: its Status and the library's message (rsmt_last_error, read on the
    /// failing thread). Checks the wrapper does itself have messages starting "Rsmt.cs: ".
    /// </summary>
    public sealed class RsmtException : Exception
    {
        public Status Status { get; private set; }

        public RsmtException(Status status, string message)
            : base(string.IsNullOrEmpty(message) ? Library.StatusString(status) : message)
        {
            Status = status;
        }
    }

    /// <summary>Library-wide calls and helpers.</summary>
    public static unsafe class Library
    {
        /// <summary>The library's ABI version, (major &lt;&lt; 16) | minor.</summary>
        public static uint AbiVersion { get { return NativeMethods.rsmt_abi_version(); } }

        /// <summary>True when the loaded library serves these bindings (same major, minor at least).</summary>
        public static bool AbiCompatible
        {
            get
            {
                uint v = NativeMethods.rsmt_abi_version();
                return (v >> 16) == NativeMethods.RSMT_ABI_VERSION_MAJOR
                    && (v & 0xFFFFu) >= NativeMethods.RSMT_ABI_VERSION_MINOR;
            }
        }

        /// <summary>The library version, e.g. "0.1.0 (tract-onnx 0.23.10)".</summary>
        public static string VersionString { get { return FromUtf8Z(NativeMethods.rsmt_version_string()); } }

        /// <summary>The library's static description of a status.</summary>
        public static string StatusString(Status status)
        {
            return FromUtf8Z(NativeMethods.rsmt_status_string((uint)status));
        }

        /// <summary>This thread's message of its last failing call ("" when none).</summary>
        public static string LastError()
        {
            UIntPtr needed = UIntPtr.Zero;
            NativeMethods.rsmt_last_error(null, UIntPtr.Zero, &needed);
            int n = (int)needed.ToUInt64();
            if (n <= 1) return "";
            byte[] buf = new byte[n];
            fixed (byte* p = buf)
            {
                NativeMethods.rsmt_last_error(p, (UIntPtr)buf.Length, &needed);
            }
            return Encoding.UTF8.GetString(buf, 0, Math.Max(0, Array.IndexOf(buf, (byte)0)));
        }

        /// <summary>
        /// Converts one pose (10 + 4*k floats for a skeleton of k joints) from convention `from`
        /// into `to`: positions change axes and units, rotations axes and handedness; joint order
        /// and rest poses are untouched (Retarget maps between skeletons). `poseOut` must have as
        /// many floats as `pose` and may be the same buffer; on error it is unchanged. ABI 1.4.
        /// </summary>
        public static void ConvertPose(Convention from, Convention to, ReadOnlySpan<float> pose, Span<float> poseOut)
        {
            Require(poseOut.Length == pose.Length, Status.WrongSize, "poseOut must have as many floats as pose");
            Status s;
            fixed (float* a = &MemoryMarshal.GetReference(pose))
            fixed (float* b = &MemoryMarshal.GetReference(poseOut))
            {
                s = NativeMethods.rsmt_convert_pose((uint)from, (uint)to, a, b, (UIntPtr)pose.Length);
            }
            Check(s);
        }

        /// <summary>As ConvertPose(from, to, pose, poseOut), into a new array.</summary>
        public static float[] ConvertPose(Convention from, Convention to, ReadOnlySpan<float> pose)
        {
            float[] output = new float[pose.Length];
            ConvertPose(from, to, pose, output);
            return output;
        }

        /// <summary>
        /// Destroys every model, style and character (engine domain reloads). Wrapper objects
        /// then hold stale handles; disposing them is harmless. Must not overlap other calls
        /// (finalizers wait for it).
        /// </summary>
        public static void DestroyAll()
        {
            Status s;
            lock (FinalizerGate) s = NativeMethods.rsmt_destroy_all();
            Check(s);
        }

        /// <summary>Held by DestroyAll and by each finalizer's destroy call.</summary>
        internal static readonly object FinalizerGate = new object();

        /// <summary>Throws RsmtException with this thread's message unless status is Ok.</summary>
        public static void Check(Status status)
        {
            if (status != Status.Ok) throw new RsmtException(status, LastError());
        }

        internal static void Require(bool ok, Status status, string message)
        {
            if (!ok) throw new RsmtException(status, "Rsmt.cs: " + message);
        }

        internal static byte[] ToUtf8Z(string s)
        {
            if (s == null) return null;
            byte[] utf8 = Encoding.UTF8.GetBytes(s);
            byte[] z = new byte[utf8.Length + 1];
            Buffer.BlockCopy(utf8, 0, z, 0, utf8.Length);
            return z;
        }

        internal static string FromUtf8Z(IntPtr p)
        {
            if (p == IntPtr.Zero) return "";
            byte* b = (byte*)p;
            int n = 0;
            while (b[n] != 0) n++;
            return Encoding.UTF8.GetString(b, n);
        }

        internal delegate Status TextCall(byte* buf, UIntPtr len, UIntPtr* needed);

        /// <summary>The two-call string pattern.</summary>
        internal static string Text(TextCall call)
        {
            UIntPtr needed = UIntPtr.Zero;
            Status probe = call(null, UIntPtr.Zero, &needed);
            if (probe != Status.BufferTooSmall) Check(probe);
            byte[] buf = new byte[(int)needed.ToUInt64()];
            fixed (byte* p = buf)
            {
                Check(call(p, (UIntPtr)buf.Length, &needed));
            }
            int end = Array.IndexOf(buf, (byte)0);
            return Encoding.UTF8.GetString(buf, 0, end < 0 ? buf.Length : end);
        }
    }

    /// <summary>
    /// Owns one rsmt handle (a ulong id). Dispose (or the finalizer) destroys it; a disposed or
    /// released object holds 0 and disposing it again does nothing. The library keeps objects
    /// reference-counted: characters keep their model and style alive, so any order of Dispose
    /// is safe, and a stale id (after Library.DestroyAll) is harmless.
    /// </summary>
    public abstract class NativeHandle : IDisposable
    {
        long id;

        protected NativeHandle(ulong id) { this.id = unchecked((long)id); }

        /// <summary>The raw handle (0 once disposed).</summary>
        public ulong Id { get { return unchecked((ulong)Interlocked.Read(ref id)); } }
        public bool IsNull { get { return Id == 0; } }

        /// <summary>Gives up ownership: returns the handle and leaves this object null.</summary>
        public ulong Release()
        {
            ulong h = unchecked((ulong)Interlocked.Exchange(ref id, 0));
            GC.SuppressFinalize(this);
            return h;
        }

        /// <summary>Destroys the handle, ignoring errors.</summary>
        public void Dispose()
        {
            ulong h = unchecked((ulong)Interlocked.Exchange(ref id, 0));
            if (h != 0) DestroyHandle(h);
            GC.SuppressFinalize(this);
        }

        /// <summary>Destroys the handle and throws on errors (a stale handle, ...); null is fine.</summary>
        public void Destroy()
        {
            ulong h = unchecked((ulong)Interlocked.Exchange(ref id, 0));
            GC.SuppressFinalize(this);
            Library.Check(DestroyHandle(h));
        }

        // On the finalizer thread: only the destroy call (see "Finalizers" at the top).
        ~NativeHandle()
        {
            ulong h = unchecked((ulong)Interlocked.Exchange(ref id, 0));
            if (h == 0) return;
            lock (Library.FinalizerGate) DestroyHandle(h);
        }

        protected abstract Status DestroyHandle(ulong handle);
    }

    /// <summary>An encoded style: immutable, shareable between characters and threads.</summary>
    public sealed class Style : NativeHandle
    {
        /// <summary>Takes ownership of a raw rsmt_style handle.</summary>
        public Style(ulong handle) : base(handle) { }

        protected override Status DestroyHandle(ulong handle)
        {
            return NativeMethods.rsmt_destroy_style(handle);
        }
    }

    /// <summary>How to create a character; unset members keep the library defaults.</summary>
    public sealed class CharacterOptions
    {
        public Convention Convention = Convention.Native;
        /// <summary>A built-in start clip (Model.StartName), or null.</summary>
        public string StartName;
        /// <summary>Or start from these poses (at least ModelInfo.MinStartFrames, frame-major).</summary>
        public float[] History;
        public ulong Seed;
        /// <summary>The starting style, or null for the model's first built-in one.</summary>
        public Style Style;
        /// <summary>Noise scale (0: most likely motion, 1: the trained distribution), or null.</summary>
        public float? NoiseScale;
        /// <summary>
        /// A retarget map of the model, or null: with one, every pose in and out (History,
        /// targets, pushed frames, steps) is a rig pose of Retarget.PoseFloats floats.
        /// </summary>
        public Retarget Retarget;
    }

    /// <summary>A loaded bundle: immutable, shareable between threads.</summary>
    public sealed unsafe class Model : NativeHandle
    {
        /// <summary>Takes ownership of a raw rsmt_model handle.</summary>
        public Model(ulong handle) : base(handle) { }

        protected override Status DestroyHandle(ulong handle)
        {
            return NativeMethods.rsmt_destroy_model(handle);
        }

        static ModelOptions Options(Weights weights)
        {
            ModelOptions o = new ModelOptions();
            o.StructSize = (uint)sizeof(ModelOptions);
            Library.Check(NativeMethods.rsmt_model_options_default(&o));
            o.Weights = (uint)weights;
            return o;
        }

        /// <summary>
        /// Loads a .rsmt file (tens to hundreds of ms; call it off the game thread), its weight
        /// matrices held as <paramref name="weights"/>.
        /// </summary>
        public static Model Load(string path, Weights weights = Weights.F32)
        {
            Library.Require(path != null, Status.NullArgument, "path is null");
            byte[] z = Library.ToUtf8Z(path);
            ModelOptions o = Options(weights);
            ulong h = 0;
            fixed (byte* p = z)
            {
                Library.Check(NativeMethods.rsmt_load_model_with_options(p, &o, &h));
            }
            return new Model(h);
        }

        /// <summary>Loads a bundle from memory (copied).</summary>
        public static Model LoadFromMemory(ReadOnlySpan<byte> bytes, Weights weights = Weights.F32)
        {
            ModelOptions o = Options(weights);
            ulong h = 0;
            fixed (byte* p = &MemoryMarshal.GetReference(bytes))
            {
                Library.Check(NativeMethods.rsmt_load_model_from_memory_with_options(p, (UIntPtr)bytes.Length, &o, &h));
            }
            return new Model(h);
        }

        /// <summary>The model embedded in the library (Status.Unsupported when there is none).</summary>
        public static Model LoadDefault(Weights weights = Weights.F32)
        {
            ModelOptions o = Options(weights);
            ulong h = 0;
            Library.Check(NativeMethods.rsmt_load_default_model_with_options(&o, &h));
            return new Model(h);
        }

        /// <summary>Facts about the model (queried each time).</summary>
        public ModelInfo Info
        {
            get
            {
                ModelInfo info = new ModelInfo();
                info.StructSize = (uint)sizeof(ModelInfo);
                Status s = NativeMethods.rsmt_get_model_info(Id, &info);
                GC.KeepAlive(this);
                Library.Check(s);
                return info;
            }
        }

        public int PoseFloats { get { return (int)Info.PoseFloats; } }

        public string Name { get { return Str((b, l, n) => NativeMethods.rsmt_get_model_name(Id, b, l, n)); } }
        public string Licence { get { return Str((b, l, n) => NativeMethods.rsmt_get_model_licence(Id, b, l, n)); } }
        public string JointName(int index) { return Str((b, l, n) => NativeMethods.rsmt_get_model_joint_name(Id, (uint)index, b, l, n)); }
        public string StyleName(int index) { return Str((b, l, n) => NativeMethods.rsmt_get_model_style_name(Id, (uint)index, b, l, n)); }
        public string StartName(int index) { return Str((b, l, n) => NativeMethods.rsmt_get_model_start_name(Id, (uint)index, b, l, n)); }

        string Str(Library.TextCall call)
        {
            string s = Library.Text(call);
            GC.KeepAlive(this);
            return s;
        }

        /// <summary>Parent index of every joint (-1 for joint 0).</summary>
        public int[] JointParents()
        {
            UIntPtr needed = UIntPtr.Zero;
            Status probe = NativeMethods.rsmt_get_model_joint_parents(Id, null, UIntPtr.Zero, &needed);
            if (probe != Status.BufferTooSmall) Library.Check(probe);
            int[] parents = new int[(int)needed.ToUInt64()];
            fixed (int* p = parents)
            {
                Library.Check(NativeMethods.rsmt_get_model_joint_parents(Id, p, (UIntPtr)parents.Length, &needed));
            }
            GC.KeepAlive(this);
            return parents;
        }

        /// <summary>
        /// Every joint's rest offset from its parent, x y z per joint (3 * JointCount floats,
        /// bundle order), in `convention`'s axes and units; offset 0 is the hips' rest position
        /// above the root. With JointParents, the model's skeleton. ABI 1.4.
        /// </summary>
        public float[] JointOffsets(Convention convention = Convention.Native)
        {
            UIntPtr needed = UIntPtr.Zero;
            Status probe = NativeMethods.rsmt_get_model_joint_offsets(Id, (uint)convention, null, UIntPtr.Zero, &needed);
            if (probe != Status.BufferTooSmall) Library.Check(probe);
            float[] offsets = new float[(int)needed.ToUInt64()];
            fixed (float* p = offsets)
            {
                Library.Check(NativeMethods.rsmt_get_model_joint_offsets(Id, (uint)convention, p, (UIntPtr)offsets.Length, &needed));
            }
            GC.KeepAlive(this);
            return offsets;
        }

        /// <summary>A new handle to built-in style `name`.</summary>
        public Style BuiltinStyle(string name)
        {
            byte[] z = Library.ToUtf8Z(name);
            ulong h = 0;
            Status s;
            fixed (byte* p = z)
            {
                s = NativeMethods.rsmt_get_builtin_style(Id, p, &h);
            }
            GC.KeepAlive(this);
            Library.Check(s);
            return new Style(h);
        }

        /// <summary>Encodes a clip (whole poses, frame-major, at `fps`) into a new style.</summary>
        public Style CreateStyle(ReadOnlySpan<float> poses, float fps, Convention convention = Convention.Native)
        {
            return CreateStyle(poses, fps, convention, null);
        }

        /// <summary>As CreateStyle, from rig poses of `retarget` (a map of this model; null: model joints).</summary>
        public Style CreateStyle(ReadOnlySpan<float> poses, float fps, Convention convention, Retarget retarget)
        {
            int n = retarget == null ? PoseFloats : retarget.PoseFloats;
            Library.Require(poses.Length % n == 0, Status.WrongSize,
                "the clip is not a whole number of poses of " + n + " floats");
            ulong h = 0;
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(poses))
            {
                ClipView v = Clip(p, poses.Length / n, n, fps, convention, retarget);
                s = NativeMethods.rsmt_create_style(Id, &v, &h);
            }
            GC.KeepAlive(this);
            GC.KeepAlive(retarget);
            Library.Check(s);
            return new Style(h);
        }

        internal static ClipView Clip(float* poses, int frames, int poseFloats, float fps, Convention convention, Retarget retarget)
        {
            ClipView v = new ClipView();
            v.StructSize = (uint)sizeof(ClipView);
            v.Frames = (uint)frames;
            v.PoseFloats = (uint)poseFloats;
            v.Fps = fps;
            v.Poses = poses;
            v.Convention = (uint)convention;
            v.Retarget = retarget == null ? 0 : retarget.Id;
            return v;
        }

        /// <summary>Matches a user rig to this model's joints (see Rig); shareable by many characters.</summary>
        public Retarget CreateRetarget(Rig rig)
        {
            Library.Require(rig != null, Status.NullArgument, "rig is null");
            return rig.Create(this);
        }

        /// <summary>A character with the defaults, this seed and convention.</summary>
        public Character CreateCharacter(ulong seed = 0, Convention convention = Convention.Native)
        {
            CharacterOptions o = new CharacterOptions();
            o.Seed = seed;
            o.Convention = convention;
            return CreateCharacter(o);
        }

        /// <summary>A character from options (names and poses are copied).</summary>
        public Character CreateCharacter(CharacterOptions options)
        {
            Library.Require(options != null, Status.NullArgument, "options is null");
            int poseFloats = options.Retarget == null ? PoseFloats : options.Retarget.PoseFloats;
            CharacterDesc d = DefaultDesc();
            d.Convention = (uint)options.Convention;
            if (options.Retarget != null) d.Retarget = options.Retarget.Id;
            d.Seed = options.Seed;
            if (options.Style != null) d.Style = options.Style.Id;
            if (options.NoiseScale.HasValue) d.NoiseScale = options.NoiseScale.Value;
            byte[] name = Library.ToUtf8Z(options.StartName);
            float[] history = options.History;
            if (history != null)
            {
                Library.Require(history.Length % poseFloats == 0, Status.WrongSize,
                    "History is not a whole number of poses of " + poseFloats + " floats");
                d.HistoryFrames = (uint)(history.Length / poseFloats);
                d.PoseFloats = (uint)poseFloats;
            }
            ulong h = 0;
            Status s;
            fixed (byte* pn = name)
            fixed (float* ph = history)
            {
                d.StartName = pn;
                d.History = ph; // null for a null or empty array
                s = NativeMethods.rsmt_create_character(Id, &d, &h);
            }
            GC.KeepAlive(this);
            GC.KeepAlive(options.Style);
            GC.KeepAlive(options.Retarget);
            Library.Check(s);
            return new Character(h, poseFloats, PoseFloats);
        }

        /// <summary>rsmt_character_desc with the library defaults.</summary>
        public static CharacterDesc DefaultDesc()
        {
            CharacterDesc d = new CharacterDesc();
            d.StructSize = (uint)sizeof(CharacterDesc);
            Library.Check(NativeMethods.rsmt_character_desc_default(&d));
            return d;
        }
    }

    /// <summary>A transition request for Character.SetTarget.</summary>
    public struct Target
    {
        /// <summary>Duration, seconds (rounded to model frames, clamped to the model's range).</summary>
        public float Seconds;
        /// <summary>Use RootVelocity (engine units per second) for the target's motion.</summary>
        public bool UseRootVelocity;
        public float RootVelocityX, RootVelocityY, RootVelocityZ;
    }

    /// <summary>One animated instance with its own state. Knows its pose size.</summary>
    public sealed unsafe class Character : NativeHandle
    {
        readonly int poseFloats;
        readonly int modelPoseFloats;

        /// <summary>Takes ownership of a raw rsmt_character handle whose poses have `poseFloats` floats.</summary>
        public Character(ulong handle, int poseFloats) : this(handle, poseFloats, poseFloats) { }

        /// <summary>As above, for a retargeted character: rig poses of `poseFloats`, model poses of `modelPoseFloats`.</summary>
        public Character(ulong handle, int poseFloats, int modelPoseFloats) : base(handle)
        {
            this.poseFloats = poseFloats;
            this.modelPoseFloats = modelPoseFloats;
        }

        protected override Status DestroyHandle(ulong handle)
        {
            return NativeMethods.rsmt_destroy_character(handle);
        }

        /// <summary>Floats per pose (10 + 4*J).</summary>
        public int PoseFloats { get { return poseFloats; } }

        /// <summary>A zeroed pose buffer.</summary>
        public float[] NewPose() { return new float[poseFloats]; }

        void Done(Status s)
        {
            GC.KeepAlive(this);
            Library.Check(s);
        }

        /// <summary>Attaches `style` from the next step on (the character keeps its own reference).</summary>
        public void SetStyle(Style style)
        {
            Status s = NativeMethods.rsmt_set_style(Id, style == null ? 0 : style.Id);
            GC.KeepAlive(style);
            Done(s);
        }

        /// <summary>Encodes a clip of model-joint poses into a style the character owns and attaches it.</summary>
        public void SetStyleClip(ReadOnlySpan<float> poses, float fps, Convention convention = Convention.Native)
        {
            SetStyleClip(poses, fps, convention, null);
        }

        /// <summary>As SetStyleClip, from rig poses of `retarget` (null: model-joint poses).</summary>
        public void SetStyleClip(ReadOnlySpan<float> poses, float fps, Convention convention, Retarget retarget)
        {
            int n = retarget == null ? -1 : retarget.PoseFloats;
            Library.Require(n < 0 || poses.Length % n == 0, Status.WrongSize,
                "the clip is not a whole number of poses of " + n + " floats");
            int frames = n < 0 ? 0 : poses.Length / n;
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(poses))
            {
                // Without a map the library checks the pose size against the model's.
                ClipView v = n < 0
                    ? ClipOfModelPoses(p, poses.Length, fps, convention)
                    : Model.Clip(p, frames, n, fps, convention, retarget);
                s = NativeMethods.rsmt_set_style_clip(Id, &v);
            }
            GC.KeepAlive(retarget);
            Done(s);
        }

        ClipView ClipOfModelPoses(float* p, int floats, float fps, Convention convention)
        {
            // A character's PoseFloats is the rig's when it is retargeted; a model-joint clip
            // then has the model's pose size, which the library knows: pass one pose's worth
            // per frame as it divides, else let the library report the mismatch.
            int n = modelPoseFloats;
            Library.Require(floats % n == 0, Status.WrongSize,
                "the clip is not a whole number of poses of " + n + " floats");
            return Model.Clip(p, floats / n, n, fps, convention, null);
        }

        /// <summary>Plans a transition to `pose` over `seconds` (a still target).</summary>
        public void SetTarget(ReadOnlySpan<float> pose, float seconds)
        {
            Target t = new Target();
            t.Seconds = seconds;
            SetTarget(pose, default(ReadOnlySpan<float>), t);
        }

        /// <summary>
        /// Plans a transition to `pose`; `prev` (or empty) is the pose one model frame before it,
        /// or use t.UseRootVelocity.
        /// </summary>
        public void SetTarget(ReadOnlySpan<float> pose, ReadOnlySpan<float> prev, Target t)
        {
            Library.Require(prev.IsEmpty || prev.Length == pose.Length, Status.WrongSize,
                "prev must have as many floats as pose");
            TargetDesc d = DefaultTargetDesc();
            d.Flags = t.UseRootVelocity ? NativeMethods.RSMT_TARGET_USE_ROOT_VELOCITY : 0u;
            d.PoseFloats = (uint)pose.Length;
            d.Seconds = t.Seconds;
            d.RootVelocity[0] = t.RootVelocityX;
            d.RootVelocity[1] = t.RootVelocityY;
            d.RootVelocity[2] = t.RootVelocityZ;
            Status s;
            fixed (float* pt = &MemoryMarshal.GetReference(pose))
            fixed (float* pp = &MemoryMarshal.GetReference(prev))
            {
                d.Target = pt;
                d.TargetPrev = pp;
                s = NativeMethods.rsmt_set_target(Id, &d);
            }
            Done(s);
        }

        /// <summary>Plans a transition from a raw descriptor (its pointers must stay pinned).</summary>
        public void SetTarget(ref TargetDesc desc)
        {
            Status s;
            fixed (TargetDesc* p = &desc)
            {
                s = NativeMethods.rsmt_set_target(Id, p);
            }
            Done(s);
        }

        /// <summary>rsmt_target_desc with the library defaults.</summary>
        public static TargetDesc DefaultTargetDesc()
        {
            TargetDesc d = new TargetDesc();
            d.StructSize = (uint)sizeof(TargetDesc);
            Library.Check(NativeMethods.rsmt_target_desc_default(&d));
            return d;
        }

        /// <summary>Overrides the initial phase of the next transition (2 * PhaseChannels floats).</summary>
        public void SetPhase(ReadOnlySpan<float> phase)
        {
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(phase))
            {
                s = NativeMethods.rsmt_set_phase(Id, p, (UIntPtr)phase.Length);
            }
            Done(s);
        }

        /// <summary>Appends an engine-animated pose and ends any transition.</summary>
        public void PushFrame(ReadOnlySpan<float> pose)
        {
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(pose))
            {
                s = NativeMethods.rsmt_push_frame(Id, p, (UIntPtr)pose.Length);
            }
            Done(s);
        }

        /// <summary>Advances one model frame; writes the pose (exactly PoseFloats floats).</summary>
        public StepFlags Step(Span<float> poseOut)
        {
            uint flags = 0;
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(poseOut))
            {
                s = NativeMethods.rsmt_step(Id, p, (UIntPtr)poseOut.Length, &flags);
            }
            Done(s);
            return (StepFlags)flags;
        }

        /// <summary>As Step, into unmanaged memory (NativeArray.GetUnsafePtr, ...) of `count` floats.</summary>
        public StepFlags Step(IntPtr poseOut, int count)
        {
            uint flags = 0;
            Done(NativeMethods.rsmt_step(Id, (float*)poseOut, (UIntPtr)count, &flags));
            return (StepFlags)flags;
        }

        /// <summary>Advances by `dtSeconds` of engine time; writes the interpolated pose.</summary>
        public StepFlags Advance(float dtSeconds, Span<float> poseOut)
        {
            uint flags = 0;
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(poseOut))
            {
                s = NativeMethods.rsmt_advance(Id, dtSeconds, p, (UIntPtr)poseOut.Length, &flags);
            }
            Done(s);
            return (StepFlags)flags;
        }

        /// <summary>As Advance, into unmanaged memory of `count` floats.</summary>
        public StepFlags Advance(float dtSeconds, IntPtr poseOut, int count)
        {
            uint flags = 0;
            Done(NativeMethods.rsmt_advance(Id, dtSeconds, (float*)poseOut, (UIntPtr)count, &flags));
            return (StepFlags)flags;
        }

        /// <summary>
        /// The root's motion between the last two emitted poses: deltaPos (3 floats: engine
        /// units), deltaRot (4 floats: x y z w); either may be empty (not wanted).
        /// </summary>
        public void GetRootMotion(Span<float> deltaPos, Span<float> deltaRot)
        {
            Library.Require(deltaPos.IsEmpty || deltaPos.Length == 3, Status.WrongSize, "deltaPos needs 3 floats");
            Library.Require(deltaRot.IsEmpty || deltaRot.Length == 4, Status.WrongSize, "deltaRot needs 4 floats");
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(deltaPos))
            fixed (float* r = &MemoryMarshal.GetReference(deltaRot))
            {
                s = NativeMethods.rsmt_get_root_motion(Id, p, r);
            }
            Done(s);
        }

        /// <summary>Model frames until the step flagged Arrived (0 when holding).</summary>
        public int FramesLeft
        {
            get
            {
                uint frames = 0;
                Done(NativeMethods.rsmt_get_frames_left(Id, &frames));
                return (int)frames;
            }
        }

        /// <summary>
        /// Writes the current pose (what the last Step wrote, or the newest history pose before
        /// any step; not Advance's interpolation) into `poseOut` (exactly PoseFloats floats)
        /// without stepping. On error `poseOut` is unchanged. ABI 1.4.
        /// </summary>
        public void GetPose(Span<float> poseOut)
        {
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(poseOut))
            {
                s = NativeMethods.rsmt_get_pose(Id, p, (UIntPtr)poseOut.Length);
            }
            Done(s);
        }

        /// <summary>The current pose, as GetPose(poseOut), in a new array.</summary>
        public float[] GetPose()
        {
            float[] pose = NewPose();
            GetPose(pose);
            return pose;
        }

        /// <summary>
        /// Places the character: moves and turns its whole history rigidly so that its root
        /// stands at `rootPosition` (3 floats) facing the heading of `rootRotation` (4 floats,
        /// x y z w; only its turn about the up axis is used), in the character's convention and
        /// units. For spawning and teleporting; refused (Status.InvalidArgument) during a
        /// transition or with a target pending. On error nothing changes. ABI 1.4.
        /// </summary>
        public void Place(ReadOnlySpan<float> rootPosition, ReadOnlySpan<float> rootRotation)
        {
            Library.Require(rootPosition.Length == 3, Status.WrongSize, "rootPosition needs 3 floats");
            Library.Require(rootRotation.Length == 4, Status.WrongSize, "rootRotation needs 4 floats");
            Status s;
            fixed (float* p = &MemoryMarshal.GetReference(rootPosition))
            fixed (float* r = &MemoryMarshal.GetReference(rootRotation))
            {
                s = NativeMethods.rsmt_place_character(Id, p, r);
            }
            Done(s);
        }

        /// <summary>
        /// The residual of the character's last arrival since its last SetTarget (root
        /// distance, facing error, largest joint angle and its joint), or null when it has not
        /// arrived since then. Nothing snaps the pose onto the target: check these numbers when
        /// a game needs the exact target. ABI 1.4.
        /// </summary>
        public Arrival? GetArrival()
        {
            Arrival a = new Arrival();
            a.StructSize = (uint)sizeof(Arrival);
            Done(NativeMethods.rsmt_get_arrival(Id, &a));
            if (a.Arrived == 0) return null;
            return a;
        }

        /// <summary>
        /// Does a pending target's re-plan now, on the calling thread (a worker), so that the
        /// next Step costs a steady step; the poses are the ones it would have had without this
        /// call. Nothing to do when no target is pending; on error the target stays pending. ABI 1.4.
        /// </summary>
        public void Prepare()
        {
            Done(NativeMethods.rsmt_prepare_target(Id));
        }

        /// <summary>As PrepareBatch(characters, statusOut) without per-character statuses.</summary>
        public static void PrepareBatch(IReadOnlyList<Character> characters)
        {
            PrepareBatch(characters, null);
        }

        /// <summary>
        /// Prepare for many characters in one rsmt_prepare_batch call (one run of each network
        /// per group of characters of one model). Characters without a pending target are left
        /// alone. `statusOut` (null, or at least characters.Count entries) gets each character's
        /// status, also when the call throws: Status.Partial when some failed (the first
        /// failure's status when none was prepared); a failed character's target stays pending.
        /// </summary>
        public static void PrepareBatch(IReadOnlyList<Character> characters, Status[] statusOut)
        {
            Library.Require(characters != null, Status.NullArgument, "characters is null");
            int n = characters.Count;
            Library.Require(statusOut == null || statusOut.Length >= n, Status.WrongSize,
                "statusOut needs characters.Count entries");
            ulong[] handles = new ulong[n];
            for (int i = 0; i < n; i++) handles[i] = characters[i] == null ? 0 : characters[i].Id;
            Status s;
            fixed (ulong* h = handles)
            fixed (Status* st = statusOut)
            {
                s = NativeMethods.rsmt_prepare_batch(h, (UIntPtr)n, st);
            }
            GC.KeepAlive(characters);
            Library.Check(s);
        }

        /// <summary>The whole state as a versioned blob (rollback, replays, save games).</summary>
        public byte[] SaveState()
        {
            UIntPtr needed = UIntPtr.Zero;
            Status probe = NativeMethods.rsmt_save_state(Id, null, UIntPtr.Zero, &needed);
            if (probe != Status.BufferTooSmall) Done(probe);
            byte[] blob = new byte[(int)needed.ToUInt64()];
            Status s;
            fixed (byte* p = blob)
            {
                s = NativeMethods.rsmt_save_state(Id, p, (UIntPtr)blob.Length, &needed);
            }
            Done(s);
            return blob;
        }

        /// <summary>Restores a blob of SaveState (same model); on error nothing changes.</summary>
        public void RestoreState(ReadOnlySpan<byte> blob)
        {
            Status s;
            fixed (byte* p = &MemoryMarshal.GetReference(blob))
            {
                s = NativeMethods.rsmt_restore_state(Id, p, (UIntPtr)blob.Length);
            }
            Done(s);
        }
    }

    /// <summary>
    /// A user rig for Model.CreateRetarget: bones with names, parents and rest local transforms,
    /// as the engine stores them (in Convention; a bone without a parent relative to the
    /// character's root). Bones are matched to the model's joints by name (Mixamo, UE
    /// Mannequin, Unity HumanBodyBones / Godot humanoid names are known; AddPair forces a
    /// match); bones without a joint keep their rest pose. Nothing is kept by the library.
    /// </summary>
    public sealed unsafe class Rig
    {
        readonly List<string> names = new List<string>();
        readonly List<int> parents = new List<int>();
        readonly List<float> rotations = new List<float>();
        readonly List<float> offsets = new List<float>();
        readonly List<string> pairs = new List<string>();

        /// <summary>Convention of the rest transforms (the engine's).</summary>
        public Convention Convention = Convention.Native;
        /// <summary>Rig lengths per model length; 0 derives it from the hip heights.</summary>
        public float Scale;
        /// <summary>The model posture the rest pose is matched against (sets the bones' roll).</summary>
        public Reference Reference = Reference.Auto;

        public int BoneCount { get { return names.Count; } }

        /// <summary>
        /// Adds a bone and returns its index: `parent` an earlier or later bone's index or -1;
        /// rest local rotation (x, y, z, w) and position relative to the parent.
        /// </summary>
        public int AddBone(string name, int parent, float qx, float qy, float qz, float qw, float px, float py, float pz)
        {
            Library.Require(name != null, Status.NullArgument, "name is null");
            names.Add(name);
            parents.Add(parent);
            rotations.Add(qx); rotations.Add(qy); rotations.Add(qz); rotations.Add(qw);
            offsets.Add(px); offsets.Add(py); offsets.Add(pz);
            return names.Count - 1;
        }

        /// <summary>Forces model joint `modelJoint` (Model.JointName) to drive rig bone `rigBone`.</summary>
        public void AddPair(string modelJoint, string rigBone)
        {
            Library.Require(modelJoint != null && rigBone != null, Status.NullArgument, "a pair name is null");
            pairs.Add(modelJoint);
            pairs.Add(rigBone);
        }

        internal Retarget Create(Model model)
        {
            int k = names.Count;
            int np = pairs.Count;
            byte[][] utf8 = new byte[k + np][];
            GCHandle[] pins = new GCHandle[k + np];
            IntPtr* ptrs = stackalloc IntPtr[k + np + 1];
            int[] par = parents.ToArray();
            float[] rot = rotations.ToArray();
            float[] off = offsets.ToArray();
            ulong h = 0;
            Status s;
            try
            {
                for (int i = 0; i < k + np; i++)
                {
                    utf8[i] = Library.ToUtf8Z(i < k ? names[i] : pairs[i - k]);
                    pins[i] = GCHandle.Alloc(utf8[i], GCHandleType.Pinned);
                    ptrs[i] = pins[i].AddrOfPinnedObject();
                }
                RigDesc d = new RigDesc();
                d.StructSize = (uint)sizeof(RigDesc);
                Library.Check(NativeMethods.rsmt_rig_desc_default(&d));
                d.Convention = (uint)Convention;
                d.BoneCount = (uint)k;
                d.PairCount = (uint)(np / 2);
                d.Scale = Scale;
                d.Reference = (uint)Reference;
                fixed (int* pp = par)
                fixed (float* pr = rot)
                fixed (float* po = off)
                {
                    d.BoneNames = k == 0 ? null : (byte**)ptrs;
                    d.Pairs = np == 0 ? null : (byte**)(ptrs + k);
                    d.Parents = pp;
                    d.RestRotations = pr;
                    d.RestOffsets = po;
                    s = NativeMethods.rsmt_create_retarget(model.Id, &d, &h);
                }
            }
            finally
            {
                for (int i = 0; i < pins.Length; i++) if (pins[i].IsAllocated) pins[i].Free();
            }
            GC.KeepAlive(model);
            Library.Check(s);
            return new Retarget(h);
        }
    }

    /// <summary>
    /// A user rig matched to a model's joints: immutable, shareable between characters and
    /// threads. Characters created with it (CharacterOptions.Retarget) take and give rig poses
    /// of PoseFloats floats: root position, root rotation, the hips bone's local position, then
    /// one local rotation per rig bone, in rig order.
    /// </summary>
    public sealed unsafe class Retarget : NativeHandle
    {
        readonly RetargetInfo info;

        /// <summary>Takes ownership of a raw rsmt_retarget handle.</summary>
        public Retarget(ulong handle) : base(handle)
        {
            RetargetInfo i = new RetargetInfo();
            i.StructSize = (uint)sizeof(RetargetInfo);
            Status s = NativeMethods.rsmt_get_retarget_info(handle, &i);
            if (s != Status.Ok)
            {
                string message = Library.LastError();
                Release();
                throw new RsmtException(s, message);
            }
            info = i;
        }

        protected override Status DestroyHandle(ulong handle)
        {
            return NativeMethods.rsmt_destroy_retarget(handle);
        }

        public RetargetInfo Info { get { return info; } }
        public int BoneCount { get { return (int)info.BoneCount; } }
        /// <summary>Floats per rig pose, 10 + 4 * BoneCount.</summary>
        public int PoseFloats { get { return (int)info.PoseFloats; } }
        /// <summary>The rig bone the model's hips drive (its local position is pose floats 7..9).</summary>
        public int HipsBone { get { return (int)info.HipsBone; } }
        public float Scale { get { return info.Scale; } }
        /// <summary>The reference in use (what Reference.Auto chose).</summary>
        public Reference Reference { get { return (Reference)info.Reference; } }

        /// <summary>The model joint driving rig bone `bone`, or -1 when it keeps its rest pose.</summary>
        public int BoneJoint(int bone)
        {
            Library.Require(bone >= 0, Status.InvalidArgument, "bone is negative");
            int j = 0;
            Status s = NativeMethods.rsmt_get_retarget_bone_joint(Id, (uint)bone, &j);
            GC.KeepAlive(this);
            Library.Check(s);
            return j;
        }

        /// <summary>A model pose → a rig pose, both in `convention` (what a retargeted character emits).</summary>
        public void ToRig(ReadOnlySpan<float> modelPose, Span<float> rigPoseOut, Convention convention)
        {
            Convert(true, modelPose, rigPoseOut, convention);
        }

        /// <summary>A rig pose → a model pose, both in `convention`.</summary>
        public void FromRig(ReadOnlySpan<float> rigPose, Span<float> modelPoseOut, Convention convention)
        {
            Convert(false, rigPose, modelPoseOut, convention);
        }

        void Convert(bool toRig, ReadOnlySpan<float> src, Span<float> dst, Convention convention)
        {
            Status s;
            fixed (float* a = &MemoryMarshal.GetReference(src))
            fixed (float* b = &MemoryMarshal.GetReference(dst))
            {
                s = toRig
                    ? NativeMethods.rsmt_retarget_to_rig(Id, (uint)convention, a, (UIntPtr)src.Length, b, (UIntPtr)dst.Length)
                    : NativeMethods.rsmt_retarget_from_rig(Id, (uint)convention, a, (UIntPtr)src.Length, b, (UIntPtr)dst.Length);
            }
            GC.KeepAlive(this);
            Library.Check(s);
        }
    }

    /// <summary>The per-character results of a batch call, in buffers reused from call to call.</summary>
    sealed class BatchBuffers
    {
        public ulong[] handles = new ulong[0];
        public int[] sizes = new int[0];
        public float[] poses = new float[0];
        public uint[] flags = new uint[0];
        public Status[] statuses = new Status[0];
        public int count;
        public int stride;

        public ReadOnlySpan<float> Poses { get { return new ReadOnlySpan<float>(poses, 0, count * stride); } }
        public ReadOnlySpan<float> GetPose(int i) { return new ReadOnlySpan<float>(poses, i * stride, sizes[i]); }

        /// <summary>Sizes the buffers for `characters`: flags 0 and statuses Ok until the call.</summary>
        public void Size(IReadOnlyList<Character> characters)
        {
            int n = characters.Count;
            int nEach = 1;
            if (handles.Length < n)
            {
                handles = new ulong[n];
                sizes = new int[n];
                flags = new uint[n];
                statuses = new Status[n];
            }
            for (int i = 0; i < n; i++)
            {
                Character c = characters[i];
                handles[i] = c == null ? 0 : c.Id;
                sizes[i] = c == null ? 0 : c.PoseFloats;
                if (sizes[i] > nEach) nEach = sizes[i];
                flags[i] = 0;
                statuses[i] = Status.Ok;
            }
            if (poses.Length < n * nEach) poses = new float[n * nEach];
            count = n;
            stride = nEach;
        }
    }

    /// <summary>What a batch call (BatchStepper, BatchJob) left for each character, in order.</summary>
    public abstract class BatchResults
    {
        internal readonly BatchBuffers b = new BatchBuffers();

        public int Count { get { return b.count; } }
        /// <summary>Floats between consecutive poses in Poses (the largest PoseFloats).</summary>
        public int Stride { get { return b.stride; } }
        /// <summary>All poses of the last call; character i's at i * Stride.</summary>
        public ReadOnlySpan<float> Poses { get { return b.Poses; } }
        public ReadOnlySpan<float> GetPose(int i) { return b.GetPose(i); }
        public StepFlags GetFlags(int i) { return (StepFlags)b.flags[i]; }
        public Status GetStatus(int i) { return b.statuses[i]; }
    }

    /// <summary>
    /// Steps many characters one model frame each in one rsmt_step_batch call, or advances them
    /// by engine time in one rsmt_advance_batch call (ABI 1.5), into buffers it owns and reuses.
    /// Step and Advance throw RsmtException with Status.Partial when some characters failed (or
    /// the first failure's status when none did); the per-character results stay readable: a
    /// failed one's GetStatus(i) says why, GetFlags(i) is None, its pose is unchanged.
    /// </summary>
    public sealed unsafe class BatchStepper : BatchResults
    {

        /// <summary>Steps every character one model frame.</summary>
        public void Step(IReadOnlyList<Character> characters)
        {
            Run(characters, false, 0);
        }

        /// <summary>
        /// Advances every character by `dtSeconds` of engine time, as Character.Advance would one
        /// by one: the characters due a model frame step together, and each pose is interpolated
        /// between that character's last two model frames.
        /// </summary>
        public void Advance(IReadOnlyList<Character> characters, float dtSeconds)
        {
            Run(characters, true, dtSeconds);
        }

        void Run(IReadOnlyList<Character> characters, bool advance, float dtSeconds)
        {
            b.Size(characters);
            int n = b.count, nEach = b.stride;
            Status s;
            fixed (ulong* h = b.handles)
            fixed (float* p = b.poses)
            fixed (uint* f = b.flags)
            fixed (Status* st = b.statuses)
            {
                s = advance
                    ? NativeMethods.rsmt_advance_batch(h, (UIntPtr)n, dtSeconds, p, (UIntPtr)nEach, f, st)
                    : NativeMethods.rsmt_step_batch(h, (UIntPtr)n, p, (UIntPtr)nEach, f, st);
            }
            GC.KeepAlive(characters);
            Library.Check(s);
        }
    }

    /// <summary>
    /// A batch step or advance that your job system runs in parts on its worker threads (a batch
    /// job, rsmt_batch_job, ABI 1.6), with the bits of BatchStepper: PrepareStep (or
    /// PrepareAdvance) returns the part count, RunPart(i) once for each part from any threads at
    /// once (a Unity IJobParallelFor's Execute, Parallel.For), Finish once all have returned; or
    /// Step / Advance with your parallel-for. The library cuts the parts from the batch alone and
    /// starts no thread. From prepare to finish the characters are held by the job (busy for
    /// every other call). The results read as BatchStepper's; Finish throws as its Step does, and
    /// finishing before every part ran, or running a part twice, is Status.InvalidArgument. Keep
    /// one per batch you step each frame: its tract states and buffers are reused.
    /// </summary>
    public sealed unsafe class BatchJob : BatchResults, IDisposable
    {
        /// <summary>The job's handle: Dispose or the finalizer destroys it.</summary>
        sealed class JobHandle : NativeHandle
        {
            public JobHandle(ulong handle) : base(handle) { }

            protected override Status DestroyHandle(ulong handle)
            {
                return NativeMethods.rsmt_destroy_batch_job(handle);
            }
        }

        readonly JobHandle handle;
        int parts;

        /// <summary>A new job (rsmt_create_batch_job).</summary>
        public BatchJob()
        {
            ulong h = 0;
            Library.Check(NativeMethods.rsmt_create_batch_job(&h));
            handle = new JobHandle(h);
        }

        /// <summary>The raw handle (0 once disposed).</summary>
        public ulong Id { get { return handle.Id; } }

        /// <summary>Destroys the job, ignoring errors (a prepared one lets its characters go).</summary>
        public void Dispose()
        {
            handle.Dispose();
        }

        /// <summary>Parts of the prepared batch.</summary>
        public int Parts { get { return parts; } }

        /// <summary>Holds the characters and cuts one model frame of each into parts; returns the part count.</summary>
        public int PrepareStep(IReadOnlyList<Character> characters)
        {
            return Prepare(characters, false, 0);
        }

        /// <summary>As PrepareStep, for an advance by `dtSeconds` of engine time.</summary>
        public int PrepareAdvance(IReadOnlyList<Character> characters, float dtSeconds)
        {
            return Prepare(characters, true, dtSeconds);
        }

        int Prepare(IReadOnlyList<Character> characters, bool advance, float dtSeconds)
        {
            b.Size(characters);
            uint p = 0;
            Status s;
            fixed (ulong* h = b.handles)
            {
                s = advance
                    ? NativeMethods.rsmt_prepare_advance_job(Id, h, (UIntPtr)b.count, dtSeconds, (UIntPtr)b.stride, &p)
                    : NativeMethods.rsmt_prepare_step_job(Id, h, (UIntPtr)b.count, (UIntPtr)b.stride, &p);
            }
            GC.KeepAlive(characters);
            Library.Check(s);
            parts = (int)p;
            return parts;
        }

        /// <summary>
        /// Runs part `i` on the calling thread (rsmt_run_job_part), from any thread. Never throws
        /// (a job system's worker cannot take an exception); a part's failure is its characters',
        /// which Finish reports again.
        /// </summary>
        public Status RunPart(int i)
        {
            return NativeMethods.rsmt_run_job_part(Id, (uint)i);
        }

        /// <summary>Ends the batch once every part has run; then read the results.</summary>
        public void Finish()
        {
            Status s;
            fixed (float* p = b.poses)
            fixed (uint* f = b.flags)
            fixed (Status* st = b.statuses)
            {
                s = NativeMethods.rsmt_finish_job(Id, p, f, st);
            }
            GC.KeepAlive(this);
            Library.Check(s);
        }

        /// <summary>PrepareStep, then `parallelFor(parts, RunPart)`, which must run every part and return when all have, then Finish.</summary>
        public void Step(IReadOnlyList<Character> characters, Action<int, Func<int, Status>> parallelFor)
        {
            parallelFor(PrepareStep(characters), RunPart);
            Finish();
        }

        /// <summary>As Step, for an advance by `dtSeconds` of engine time.</summary>
        public void Advance(IReadOnlyList<Character> characters, float dtSeconds, Action<int, Func<int, Status>> parallelFor)
        {
            parallelFor(PrepareAdvance(characters, dtSeconds), RunPart);
            Finish();
        }
    }
}
