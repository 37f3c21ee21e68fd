// Engine-free parts of the Unity package: the math and bookkeeping that RsmtWorld and
// RsmtCharacter do, with no UnityEngine types, so that tests/native/csharp_binding.rs compiles and
// runs them under mono against the real library (mcs -langversion:7.2).
//
// Everything here is in the Unity convention (left-handed, +Y up, +Z front, metres): the rig
// poses of a character created with Convention.Unity.

using System;
using System.Collections.Generic;
using System.Threading.Tasks;

namespace Rsmt.Unity
{
    /// <summary>A 3-vector of floats (UnityEngine.Vector3 without the engine).</summary>
    public struct Vec3f
    {
        public float x, y, z;
        public Vec3f(float x, float y, float z) { this.x = x; this.y = y; this.z = z; }
        public static Vec3f operator +(Vec3f a, Vec3f b) { return new Vec3f(a.x + b.x, a.y + b.y, a.z + b.z); }
        public static Vec3f operator -(Vec3f a, Vec3f b) { return new Vec3f(a.x - b.x, a.y - b.y, a.z - b.z); }
        public static Vec3f operator *(Vec3f a, float s) { return new Vec3f(a.x * s, a.y * s, a.z * s); }
        public float Length { get { return (float)Math.Sqrt(x * x + y * y + z * z); } }
    }

    /// <summary>A rotation quaternion x, y, z, w (UnityEngine.Quaternion without the engine).</summary>
    public struct Quatf
    {
        public float x, y, z, w;
        public Quatf(float x, float y, float z, float w) { this.x = x; this.y = y; this.z = z; this.w = w; }
        public static readonly Quatf Identity = new Quatf(0, 0, 0, 1);

        public static Quatf operator *(Quatf a, Quatf b)
        {
            return new Quatf(
                a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
                a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
                a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
                a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z);
        }

        public Quatf Inverse { get { return new Quatf(-x, -y, -z, w); } }

        public Vec3f Rotate(Vec3f v)
        {
            // v + 2w (q × v) + 2 q × (q × v)
            float tx = 2 * (y * v.z - z * v.y), ty = 2 * (z * v.x - x * v.z), tz = 2 * (x * v.y - y * v.x);
            return new Vec3f(v.x + w * tx + (y * tz - z * ty), v.y + w * ty + (z * tx - x * tz), v.z + w * tz + (x * ty - y * tx));
        }

        public Quatf Normalized
        {
            get
            {
                float n = (float)Math.Sqrt(x * x + y * y + z * z + w * w);
                return n > 0 ? new Quatf(x / n, y / n, z / n, w / n) : Identity;
            }
        }

        /// <summary>A rotation of `radians` about +Y (the up axis).</summary>
        public static Quatf Yaw(float radians)
        {
            return new Quatf(0, (float)Math.Sin(radians / 2), 0, (float)Math.Cos(radians / 2));
        }

        /// <summary>The yaw (about +Y) of this rotation's front (+Z) projected on the ground, radians.</summary>
        public float YawAngle
        {
            get
            {
                Vec3f f = Rotate(new Vec3f(0, 0, 1));
                return (float)Math.Atan2(f.x, f.z);
            }
        }
    }

    /// <summary>Reads and writes the fields of a rig pose (10 + 4*K floats).</summary>
    public static class RigPose
    {
        public static Vec3f RootPosition(ReadOnlySpan<float> p) { return new Vec3f(p[0], p[1], p[2]); }
        public static Quatf RootRotation(ReadOnlySpan<float> p) { return new Quatf(p[3], p[4], p[5], p[6]); }
        public static Vec3f HipsPosition(ReadOnlySpan<float> p) { return new Vec3f(p[7], p[8], p[9]); }
        public static Quatf Local(ReadOnlySpan<float> p, int bone)
        {
            int o = 10 + 4 * bone;
            return new Quatf(p[o], p[o + 1], p[o + 2], p[o + 3]);
        }

        public static void SetRoot(Span<float> p, Vec3f pos, Quatf rot)
        {
            p[0] = pos.x; p[1] = pos.y; p[2] = pos.z;
            p[3] = rot.x; p[4] = rot.y; p[5] = rot.z; p[6] = rot.w;
        }

        public static void SetHips(Span<float> p, Vec3f pos) { p[7] = pos.x; p[8] = pos.y; p[9] = pos.z; }

        public static void SetLocal(Span<float> p, int bone, Quatf q)
        {
            int o = 10 + 4 * bone;
            p[o] = q.x; p[o + 1] = q.y; p[o + 2] = q.z; p[o + 3] = q.w;
        }

        /// <summary>
        /// Bone rotations relative to the character root from a rig pose's local rotations:
        /// `parents[k]` (-1: the root) must come before k in `order` (any parent-first order).
        /// Engine code multiplies by the root's world rotation and assigns them.
        /// </summary>
        public static void RootSpaceRotations(ReadOnlySpan<float> pose, int[] parents, int[] order, Quatf[] output)
        {
            for (int i = 0; i < order.Length; i++)
            {
                int k = order[i];
                Quatf l = Local(pose, k).Normalized;
                output[k] = parents[k] < 0 ? l : output[parents[k]] * l;
            }
        }

        /// <summary>A parent-first order of bones with these parents (a cycle throws).</summary>
        public static int[] ParentFirstOrder(int[] parents)
        {
            var order = new List<int>(parents.Length);
            var placed = new bool[parents.Length];
            for (int pass = 0; pass < parents.Length && order.Count < parents.Length; pass++)
                for (int k = 0; k < parents.Length; k++)
                    if (!placed[k] && (parents[k] < 0 || placed[parents[k]]))
                    {
                        placed[k] = true;
                        order.Add(k);
                    }
            if (order.Count != parents.Length)
                throw new RsmtException(Status.InvalidArgument, "Rsmt.Unity: the bone parents form a cycle");
            return order.ToArray();
        }
    }

    /// <summary>
    /// Where rsmt's world sits in the engine's: a yaw, a scale and a translation, fixed when a
    /// character starts, so that the start pose appears at the character's transform. rsmt's
    /// lengths are the rig's own (the character's local space: RsmtCharacter reads the rig
    /// divided by the character's scale), engine lengths are Scale times those: every position
    /// and length between the two goes through here (root motion, targets, pushed bones, the
    /// hips), so a scaled character's feet keep pace with its root. default(RootFrame) is the
    /// identity (no turn, no offset, scale 1).
    /// </summary>
    public struct RootFrame
    {
        // All zero in default(RootFrame): read as the identity turn and scale 1.
        Quatf yaw;
        Vec3f offset;
        float scale;

        public static readonly RootFrame Identity = default(RootFrame);

        Quatf Turn { get { return yaw.x == 0 && yaw.y == 0 && yaw.z == 0 && yaw.w == 0 ? Quatf.Identity : yaw; } }

        /// <summary>Engine length per rsmt length (1 unless set).</summary>
        public float Scale { get { return scale > 0 ? scale : 1f; } }

        /// <summary>No turn or offset yet, and this scale (a character before its first pose).</summary>
        public static RootFrame Unaligned(float scale)
        {
            RootFrame f = Identity;
            f.scale = scale > 0 ? scale : 1f;
            return f;
        }

        /// <summary>Places rsmt's pose root (`poseRootPos`, `poseRootRot`) at the engine transform.</summary>
        public static RootFrame Align(Vec3f enginePos, Quatf engineRot, Vec3f poseRootPos, Quatf poseRootRot, float scale = 1f)
        {
            RootFrame f = Unaligned(scale);
            f.yaw = Quatf.Yaw(engineRot.YawAngle - poseRootRot.YawAngle);
            f.offset = enginePos - f.yaw.Rotate(poseRootPos * f.Scale);
            return f;
        }

        public Vec3f ToEngine(Vec3f p) { return Turn.Rotate(p * Scale) + offset; }
        public Quatf ToEngine(Quatf q) { return Turn * q; }
        public Vec3f FromEngine(Vec3f p) { return Turn.Inverse.Rotate(p - offset) * (1f / Scale); }
        public Quatf FromEngine(Quatf q) { return Turn.Inverse * q; }
        /// <summary>A displacement (root motion): rotated and scaled, not offset.</summary>
        public Vec3f DeltaToEngine(Vec3f d) { return Turn.Rotate(d * Scale); }
        /// <summary>A bone-local length (a rest offset, the hips position): scaled only.</summary>
        public Vec3f LengthToEngine(Vec3f v) { return v * Scale; }
        public Vec3f LengthFromEngine(Vec3f v) { return v * (1f / Scale); }
    }

    /// <summary>
    /// Every character of a world, advanced together by engine time with one
    /// rsmt_advance_batch call per frame: the library's clock steps each character's model
    /// frames at its fps (at most one second of them per call; a longer stall is dropped) and
    /// interpolates the pose shown between its last two model frames. Characters join and leave
    /// between calls; a character whose advance fails is reported through OnFailure and keeps
    /// its pose.
    /// </summary>
    public sealed class CharacterSet
    {
        sealed class Entry
        {
            public Character character;
            public float[] shown;
            public bool advanced;
        }

        readonly List<Entry> entries = new List<Entry>();
        readonly List<Character> order = new List<Character>();
        readonly BatchStepper stepper = new BatchStepper();
        BatchJob job;

        /// <summary>Called with a character and its status when its batch entry failed.</summary>
        public Action<Character, Status> OnFailure;

        public int Count { get { return entries.Count; } }

        public void Add(Character c)
        {
            if (c == null) throw new RsmtException(Status.NullArgument, "Rsmt.Unity: character is null");
            if (IndexOf(c) >= 0) return;
            var e = new Entry();
            e.character = c;
            e.shown = c.NewPose();
            entries.Add(e);
        }

        public void Remove(Character c)
        {
            int i = IndexOf(c);
            if (i >= 0) entries.RemoveAt(i);
        }

        int IndexOf(Character c)
        {
            for (int i = 0; i < entries.Count; i++) if (entries[i].character == c) return i;
            return -1;
        }

        /// <summary>Advances every character by `dtSeconds` of engine time (a NaN, infinite or negative dt advances nothing).</summary>
        public void Advance(float dtSeconds)
        {
            if (!Order(dtSeconds)) return;
            try
            {
                stepper.Advance(order, dtSeconds);
            }
            catch (RsmtException e)
            {
                if (e.Status != Status.Partial && OnFailure == null) throw;
            }
            Collect(stepper);
        }

        /// <summary>
        /// Advance through a batch job whose parts run on the engine's worker threads, with the same
        /// poses to the bit: `runParts(job, parts)` must call job.RunPart(i) for every i in
        /// [0, parts), on any threads, and return when all have (RsmtWorld schedules an
        /// IJobParallelFor over them and completes it).
        /// </summary>
        public void AdvanceParallel(float dtSeconds, Action<BatchJob, int> runParts)
        {
            if (!Order(dtSeconds)) return;
            if (job == null) job = new BatchJob();
            try
            {
                runParts(job, job.PrepareAdvance(order, dtSeconds));
                job.Finish();
            }
            catch (RsmtException e)
            {
                if (e.Status != Status.Partial && OnFailure == null) throw;
            }
            Collect(job);
        }

        /// <summary>Disposes the batch job of AdvanceParallel, if any (a prepared one lets its characters go).</summary>
        public void DisposeJob()
        {
            if (job != null) job.Dispose();
            job = null;
        }

        /// <summary>The characters in `order`; false when there is nothing to advance.</summary>
        bool Order(float dtSeconds)
        {
            if (entries.Count == 0 || !(dtSeconds >= 0) || float.IsInfinity(dtSeconds)) return false;
            order.Clear();
            for (int i = 0; i < entries.Count; i++) order.Add(entries[i].character);
            return true;
        }

        /// <summary>Takes each character's shown pose from the batch's results, or reports its failure.</summary>
        void Collect(BatchResults results)
        {
            for (int i = 0; i < entries.Count; i++)
            {
                Entry e = entries[i];
                Status st = results.GetStatus(i);
                if (st != Status.Ok)
                {
                    if (OnFailure != null) OnFailure(e.character, st);
                    continue;
                }
                results.GetPose(i).CopyTo(e.shown);
                e.advanced = true;
            }
        }

        /// <summary>The newest model frame of `c`, where a new target starts from (false before its first Advance).</summary>
        public bool Latest(Character c, Span<float> output)
        {
            int i = IndexOf(c);
            if (i < 0 || !entries[i].advanced) return false;
            c.GetPose(output);
            return true;
        }

        /// <summary>The pose of `c` the last Advance showed, between its last two model frames (false before its first Advance).</summary>
        public bool Sample(Character c, Span<float> output)
        {
            int i = IndexOf(c);
            if (i < 0 || !entries[i].advanced) return false;
            entries[i].shown.AsSpan().CopyTo(output);
            return true;
        }
    }

    /// <summary>
    /// A model loading on a thread-pool thread (tens to hundreds of milliseconds), polled from
    /// the main thread: TryTake hands over the model, or the load's error, once it is done.
    /// Abandon disposes whatever the load still produces.
    /// </summary>
    public sealed class ModelLoad
    {
        readonly Task<Model> task;
        bool taken;

        public ModelLoad(Func<Model> load) { task = Task.Run(load); }

        /// <summary>True once the load has finished (loaded or failed).</summary>
        public bool IsDone { get { return task.IsCompleted; } }

        /// <summary>False while loading; then true once, with the model, or null and the error.</summary>
        public bool TryTake(out Model model, out Exception error)
        {
            model = null;
            error = null;
            if (taken || !task.IsCompleted) return false;
            taken = true;
            if (task.IsFaulted) error = task.Exception.InnerException ?? task.Exception;
            else model = task.Result;
            return true;
        }

        /// <summary>Gives the load up: its model, when it comes, is disposed (on a pool thread).</summary>
        public void Abandon()
        {
            if (taken) return;
            taken = true;
            task.ContinueWith(t => { if (t.Status == TaskStatus.RanToCompletion) t.Result.Dispose(); });
        }
    }

    /// <summary>Helpers for building a rig from engine objects.</summary>
    public static class RigBones
    {
        /// <summary>
        /// The distinct non-null entries of several bone lists (skinned meshes' bones), in the
        /// order first seen, keeping those `keep` accepts (null: all).
        /// </summary>
        public static List<T> Collect<T>(IEnumerable<T[]> lists, Func<T, bool> keep) where T : class
        {
            var seen = new HashSet<T>();
            var bones = new List<T>();
            foreach (T[] list in lists)
            {
                if (list == null) continue;
                foreach (T b in list)
                    if (b != null && (keep == null || keep(b)) && seen.Add(b)) bones.Add(b);
            }
            return bones;
        }
    }
}
