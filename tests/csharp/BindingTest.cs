// The C# bindings (bindings/csharp/Rsmt.cs) against the real librsmt on a bundle (args[0],
// tests/fixtures/tiny.rsmt): struct layouts (printed as "layout ..." lines, compared with the C
// compiler's by tests/native/csharp_binding.rs), load, model queries, characters, built-in and clip
// styles, targets, single, advance and batch steps (batch equal to single), arrival on the
// planned frame, save/restore, Dispose / finalizer semantics, ABI 1.4 (GetPose, Place,
// GetArrival, Prepare / PrepareBatch, JointOffsets, ConvertPose), ABI 1.6 (BatchJob on
// Parallel.For, bit for bit BatchStepper's), ABI 1.5 (BatchStepper.Advance
// against Character.Advance), and every error path: each comes
// back as RsmtException with the library's status and message. Raw NativeMethods calls cover
// the NULL-pointer paths the wrappers never take. Prints "N passed, M failed"; exit code 0 only
// when nothing failed. C# 7.2 (mcs -unsafe -langversion:7.2).

using System;
using System.Collections.Generic;
using System.IO;
using System.Reflection;
using System.Runtime.InteropServices;
using System.Text;
using Rsmt;

static unsafe class BindingTest
{
    static int passed, failed;
    static ModelInfo info;
    static int N;

    static void Check(bool ok, string what)
    {
        if (ok) { passed++; return; }
        failed++;
        var frame = new System.Diagnostics.StackTrace(1, true).GetFrame(0);
        Console.WriteLine("FAILED {0} (line {1})\n    (last error: {2})", what,
            frame == null ? 0 : frame.GetFileLineNumber(), Library.LastError());
    }

    /// Expects `body` to throw RsmtException with `want` and the library's message (the
    /// thread's rsmt_last_error right after the failure, non-empty); `wrapper` for the checks
    /// Rsmt.cs does itself ("Rsmt.cs: ..." messages).
    static void Fails(Status want, string what, Action body, bool wrapper = false)
    {
        try
        {
            body();
            Check(false, what + ": did not throw");
        }
        catch (RsmtException e)
        {
            Check(e.Status == want, what + ": status " + e.Status + ", wanted " + want + " (" + e.Message + ")");
            if (wrapper)
                Check(e.Message.StartsWith("Rsmt.cs: "), what + ": wrapper message '" + e.Message + "'");
            else
            {
                string lib = Library.LastError();
                Check(e.Message.Length > 0 && e.Message == lib,
                    what + ": message '" + e.Message + "' vs rsmt_last_error '" + lib + "'");
            }
        }
        catch (Exception e)
        {
            Check(false, what + ": threw " + e.GetType().Name + ": " + e.Message);
        }
    }

    static void Is(Status want, Status got, string what)
    {
        Check(got == want, what + ": " + got + ", wanted " + want);
    }

    static float MaxDiff(ReadOnlySpan<float> a, ReadOnlySpan<float> b)
    {
        float m = 0;
        for (int i = 0; i < a.Length; i++)
        {
            float d = Math.Abs(a[i] - b[i]);
            if (!(d <= m)) m = float.IsNaN(d) ? float.PositiveInfinity : d;
        }
        return m;
    }

    static bool AllFinite(ReadOnlySpan<float> p)
    {
        for (int i = 0; i < p.Length; i++)
            if (float.IsNaN(p[i]) || float.IsInfinity(p[i])) return false;
        return true;
    }

    static float[] Current(Character c)
    {
        float[] p = c.NewPose();
        Check(c.Step(p) == StepFlags.Holding, "a holding step");
        return p;
    }

    static float[] Record(Model model, ulong seed, int frames)
    {
        Character c = model.CreateCharacter(seed);
        try
        {
            float[] target = Current(c);
            target[0] += 0.5f;
            target[2] += 2.0f;
            c.SetTarget(target, 2.5f);
            float[] clip = new float[frames * N];
            for (int k = 0; k < frames; k++) c.Step(new Span<float>(clip, k * N, N));
            return clip;
        }
        finally { c.Dispose(); }
    }

    static string Snake(string pascal)
    {
        var sb = new StringBuilder();
        for (int i = 0; i < pascal.Length; i++)
        {
            char ch = pascal[i];
            if (char.IsUpper(ch) && i > 0) sb.Append('_');
            sb.Append(char.ToLowerInvariant(ch));
        }
        return sb.ToString();
    }

    static void PrintLayouts()
    {
        Type[] types = { typeof(CharacterDesc), typeof(ClipView), typeof(TargetDesc), typeof(ModelInfo),
                         typeof(RigDesc), typeof(RetargetInfo), typeof(ModelOptions), typeof(Arrival) };
        foreach (Type t in types)
        {
            string c = "rsmt_" + Snake(t.Name);
            Console.WriteLine("layout {0} size {1}", c, Marshal.SizeOf(t));
            foreach (FieldInfo f in t.GetFields(BindingFlags.Public | BindingFlags.Instance))
                Console.WriteLine("layout {0}.{1} {2}", c, Snake(f.Name), Marshal.OffsetOf(t, f.Name).ToInt64());
        }
    }

    static void TestLibrary()
    {
        Check(Library.AbiVersion == NativeMethods.RSMT_ABI_VERSION, "abi version");
        Check(Library.AbiCompatible, "abi compatible");
        Check(Library.VersionString.Length > 0, "version string");
        Check(Library.StatusString(Status.Partial) == "some items of a batched call failed", "status string");
        Check(Library.StatusString((Status)12345) == "unknown status", "unknown status string");
    }

    static void TestModelQueries(Model model)
    {
        Check(info.JointCount > 0 && info.PoseFloats == 10 + 4 * info.JointCount, "pose floats");
        Check(info.Fps > 0 && info.MinDurationFrames <= info.MaxDurationFrames, "fps, durations");
        Check(model.StyleName(0) == "neutral", "style name");
        Check(model.StartName(0) == "walk", "start name");
        Check(model.JointName(0).Length > 0, "joint name");
        Check(model.Name.Length > 0 && model.Licence.Length > 0, "name, licence");
        int[] parents = model.JointParents();
        Check(parents.Length == info.JointCount && parents[0] == -1, "parents");
        Check(model.PoseFloats == N, "Model.PoseFloats");
        Check(info.Weights == (uint)Weights.F32, "f32 weights by default");
        Fails(Status.InvalidArgument, "unknown weights", () => Model.Load(modelPath, (Weights)7));
        using (Model half = Model.LoadFromMemory(System.IO.File.ReadAllBytes(modelPath), Weights.F16))
        {
            Check(half.Info.Weights == (uint)Weights.F16 && half.PoseFloats == N, "f16 model");
        }
    }

    static void TestArrival(Model model)
    {
        CharacterDesc defaults = Model.DefaultDesc();
        Check(defaults.NoiseScale == 1.0f && defaults.Style == 0 && defaults.Convention == 0, "desc defaults");
        Style neutral = model.BuiltinStyle("neutral");
        var o = new CharacterOptions();
        o.Seed = 7;
        o.StartName = "walk";
        o.Style = neutral;
        using (Character c = model.CreateCharacter(o))
        {
            neutral.Dispose(); // the character keeps its own reference
            Check(neutral.IsNull, "disposed style is null");
            Check(c.PoseFloats == N, "Character.PoseFloats");
            float[] cur = Current(c);
            Check(AllFinite(cur), "finite start");
            float[] target = (float[])cur.Clone();
            target[2] += 1.2f; // 1.2 m forward (native +Z)
            var t = new Target();
            t.Seconds = 1.1f;
            t.UseRootVelocity = true;
            t.RootVelocityZ = 1.0f;
            c.SetTarget(target, default(ReadOnlySpan<float>), t);
            int planned = (int)Math.Floor(t.Seconds * info.Fps + 0.5f);
            Check(c.FramesLeft == planned, "frames left " + c.FramesLeft + " vs " + planned);
            float[] output = c.NewPose();
            int arrivedAt = 0;
            for (int k = 0; k < planned; k++)
            {
                StepFlags f = c.Step(output);
                Check(f == (k + 1 < planned ? StepFlags.InTransition : StepFlags.Arrived), "flags at " + k + ": " + f);
                if ((f & StepFlags.Arrived) != 0) arrivedAt = k + 1;
                Check(AllFinite(output), "finite step");
            }
            Console.WriteLine("arrived after {0} frames (planned {1})", arrivedAt, planned);
            Check(arrivedAt == planned, "arrival frame");
            Check(c.FramesLeft == 0, "no frames left");
            float[] dp = new float[3], dr = new float[4];
            c.GetRootMotion(dp, dr);
            Check(AllFinite(dp) && AllFinite(dr), "root motion");
            c.GetRootMotion(dp, Span<float>.Empty);
            float[] reached = (float[])output.Clone();
            Check(c.Step(output) == StepFlags.Holding && MaxDiff(output, reached) == 0, "holds the reached pose");

            c.SetTarget(reached, 0.01f);
            Check(c.Step(output) == (StepFlags.InTransition | StepFlags.Clamped), "clamped");
            for (int k = 0; k < 9; k++) c.Advance(1.0f / 90.0f, output);
            Check(AllFinite(output), "advance");
            IntPtr unmanaged = Marshal.AllocHGlobal(N * sizeof(float));
            try
            {
                c.Advance(0.0f, unmanaged, N);
                c.Step(unmanaged, N);
            }
            finally { Marshal.FreeHGlobal(unmanaged); }
            c.PushFrame(reached);
            Check(c.Step(output) == StepFlags.Holding && MaxDiff(output, reached) == 0, "pushed frame");

            TargetDesc raw = Character.DefaultTargetDesc();
            Check(raw.Seconds == 1.0f && raw.Flags == 0, "target desc defaults");
            fixed (float* p = target)
            {
                raw.Target = p;
                raw.PoseFloats = (uint)N;
                raw.Seconds = 0.5f;
                c.SetTarget(ref raw);
            }
            Check(c.Step(output) == StepFlags.InTransition, "raw target");
        }
    }

    static void TestStyles(Model model)
    {
        float[] clip = Record(model, 3, 40);
        Style s = model.CreateStyle(clip, info.Fps);
        Check(!s.IsNull, "clip style");
        Character c = model.CreateCharacter(1);
        c.SetStyle(s);
        s.Dispose();
        c.SetStyleClip(clip, 2 * info.Fps); // resampled to half the frames
        c.Step(c.NewPose());
        Style b = model.BuiltinStyle("neutral");
        c.SetStyle(b);
        b.Destroy();
        b.Destroy(); // null: nothing to do
        c.Dispose();
    }

    // Dispose, Release, the finalizer.
    static void TestLifetimes(string path)
    {
        Model m = Model.Load(path);
        Character a = m.CreateCharacter(11);
        ulong id = a.Id;
        a.Dispose();
        Check(a.IsNull && a.Id == 0, "disposed character is null");
        a.Dispose(); // a no-op
        a.Destroy(); // null: no error
        Is(Status.StaleHandle, NativeMethods.rsmt_destroy_character(id), "the handle is gone");
        Fails(Status.NullHandle, "step on a disposed character", delegate { a.Step(new float[N]); });

        Character b = m.CreateCharacter(12);
        ulong raw = b.Release();
        Check(b.IsNull, "released is null");
        b.Dispose(); // does not destroy the released handle
        var back = new Character(raw, N);
        Check(back.Step(back.NewPose()) == StepFlags.Holding, "adopted handle steps");

        // Disposing the model under a live character: it keeps running.
        m.Dispose();
        Check(back.Step(back.NewPose()) == StepFlags.Holding, "character outlives its model object");
        back.Dispose();

        // An object dropped without Dispose is destroyed by its finalizer.
        ulong leaked = MakeGarbage(path);
        for (int k = 0; k < 3; k++)
        {
            GC.Collect();
            GC.WaitForPendingFinalizers();
        }
        float[] pose = new float[N];
        Status st;
        fixed (float* p = pose)
        {
            st = NativeMethods.rsmt_step(leaked, p, (UIntPtr)N, null);
        }
        Is(Status.StaleHandle, st, "finalizer destroyed the character");
    }

    [System.Runtime.CompilerServices.MethodImpl(System.Runtime.CompilerServices.MethodImplOptions.NoInlining)]
    static ulong MakeGarbage(string path)
    {
        Model m = Model.Load(path);
        Character c = m.CreateCharacter(99);
        return c.Id;
    }

    static void TestBatch(Model model)
    {
        const int K = 5;
        var single = new List<Character>();
        var batch = new List<Character>();
        for (int i = 0; i < K; i++)
        {
            single.Add(model.CreateCharacter((ulong)i, Convention.Native));
            batch.Add(model.CreateCharacter((ulong)i, Convention.Native));
            float[] cur = Current(single[i]);
            Current(batch[i]);
            if (i == K - 1) continue; // holds
            cur[0] += 0.3f * i;
            cur[2] += 1.5f;
            single[i].SetTarget(cur, 0.5f + 0.25f * i);
            batch[i].SetTarget(cur, 0.5f + 0.25f * i);
        }
        var stepper = new BatchStepper();
        float[] one = new float[N];
        float worst = 0;
        bool allHolding = true;
        int frames = (int)info.MaxDurationFrames + 2;
        for (int frame = 0; frame < frames; frame++)
        {
            stepper.Step(batch);
            Check(stepper.Count == K && stepper.Stride == N, "batch size");
            for (int i = 0; i < K; i++)
            {
                StepFlags f = single[i].Step(one);
                Check(f == stepper.GetFlags(i) && stepper.GetStatus(i) == Status.Ok, "batch flags");
                worst = Math.Max(worst, MaxDiff(one, stepper.GetPose(i)));
                if (frame == frames - 1) allHolding &= f == StepFlags.Holding;
            }
        }
        Console.WriteLine("batch vs single, {0} characters x {1} frames: max |difference| {2:G3}", K, frames, worst);
        Check(worst <= 1e-5f, "batch equals single");
        Check(allHolding, "all arrived");
        Check(stepper.Poses.Length == K * N, "Poses");
        stepper.Step(new List<Character>());
        Check(stepper.Count == 0, "empty batch");

        // A failed character fails alone: Partial, and its status is readable afterwards.
        var mixed = new List<Character> { model.CreateCharacter(40), model.CreateCharacter(41), model.CreateCharacter(42) };
        Is(Status.Ok, NativeMethods.rsmt_destroy_character(mixed[1].Id), "destroy behind its back");
        Fails(Status.Partial, "batch with a stale character", delegate { stepper.Step(mixed); });
        Check(stepper.GetStatus(0) == Status.Ok && stepper.GetStatus(1) == Status.StaleHandle
            && stepper.GetStatus(2) == Status.Ok, "per-character statuses");
        Check(stepper.GetFlags(0) == StepFlags.Holding && stepper.GetFlags(1) == StepFlags.None, "per-character flags");
        Fails(Status.StaleHandle, "batch with only a stale character", delegate { stepper.Step(new List<Character> { mixed[1] }); });
        Fails(Status.Partial, "batch with a duplicate", delegate { stepper.Step(new List<Character> { mixed[0], mixed[0] }); });
        Check(stepper.GetStatus(0) == Status.Ok && stepper.GetStatus(1) == Status.InvalidArgument, "duplicate fails alone");
        Fails(Status.NullHandle, "batch with a null character", delegate { stepper.Step(new List<Character> { null }); });
        foreach (Character c in mixed) c.Dispose();
        foreach (Character c in single) c.Dispose();
        foreach (Character c in batch) c.Dispose();
    }

    // ABI 1.5: BatchStepper.Advance (rsmt_advance_batch) against Character.Advance one by one,
    // on an uneven engine clock, and its failures.
    static void TestAdvanceBatch(Model model)
    {
        const int K = 3;
        var single = new List<Character>();
        var batch = new List<Character>();
        for (int i = 0; i < K; i++)
        {
            single.Add(model.CreateCharacter((ulong)i + 50, Convention.Unity));
            batch.Add(model.CreateCharacter((ulong)i + 50, Convention.Unity));
            if (i == K - 1) continue; // holds
            float[] cur = single[i].GetPose();
            cur[2] += 1.0f + 0.5f * i;
            single[i].SetTarget(cur, 0.6f + 0.3f * i);
            batch[i].SetTarget(cur, 0.6f + 0.3f * i);
        }
        float[] dts = { 1f / 60, 0.1f, 0f, 1f / 144, 0.05f };
        var stepper = new BatchStepper();
        float[] one = new float[N];
        float worst = 0;
        int arrived = 0;
        for (int frame = 0; frame < 60; frame++)
        {
            float dt = dts[frame % dts.Length];
            stepper.Advance(batch, dt);
            for (int i = 0; i < K; i++)
            {
                StepFlags f = single[i].Advance(dt, one);
                Check(f == stepper.GetFlags(i) && stepper.GetStatus(i) == Status.Ok, "advance batch flags");
                worst = Math.Max(worst, MaxDiff(one, stepper.GetPose(i)));
                if ((f & StepFlags.Arrived) != 0) arrived++;
            }
        }
        Console.WriteLine("advance batch vs advance, {0} characters x 60 engine frames: max |difference| {1:G3}", K, worst);
        Check(worst <= 1e-5f, "advance batch equals advance");
        Check(arrived == K - 1, "both targets reached: " + arrived);
        Fails(Status.NotFinite, "advance batch by NaN", delegate { stepper.Advance(batch, float.NaN); });
        Fails(Status.InvalidArgument, "advance batch backwards", delegate { stepper.Advance(batch, -1f); });
        Is(Status.Ok, NativeMethods.rsmt_destroy_character(batch[1].Id), "destroy behind its back");
        Fails(Status.Partial, "advance batch with a stale character", delegate { stepper.Advance(batch, 0.1f); });
        Check(stepper.GetStatus(0) == Status.Ok && stepper.GetStatus(1) == Status.StaleHandle
            && stepper.GetFlags(1) == StepFlags.None && stepper.GetFlags(2) == StepFlags.Holding,
            "advance batch per-character results");
        foreach (Character c in single) c.Dispose();
        foreach (Character c in batch) c.Dispose();
    }

    static ReadOnlySpan<uint> Bits(ReadOnlySpan<float> v) { return MemoryMarshal.Cast<float, uint>(v); }

    // ABI 1.6: BatchJob against BatchStepper, bit for bit: 80 characters (every seventh holding)
    // stepped and advanced, the parts on Parallel.For; then by hand, last part first, and the
    // misuse errors.
    static void TestBatchJob(Model model)
    {
        const int K = 80;
        var serial = new List<Character>();
        var jobbed = new List<Character>();
        for (int i = 0; i < K; i++)
        {
            serial.Add(model.CreateCharacter((ulong)i + 300, i % 2 == 0 ? Convention.Native : Convention.Unity));
            jobbed.Add(model.CreateCharacter((ulong)i + 300, i % 2 == 0 ? Convention.Native : Convention.Unity));
            if (i % 7 == 6) continue; // holds
            float[] cur = serial[i].GetPose();
            cur[2] += 1.0f + 0.01f * i;
            serial[i].SetTarget(cur, 0.6f + 0.02f * (i % 20));
            jobbed[i].SetTarget(cur, 0.6f + 0.02f * (i % 20));
        }
        var stepper = new BatchStepper();
        bool same = true;
        int most = 0;
        using (var job = new BatchJob())
        {
            Action<int, Func<int, Status>> parallelFor = (parts, run) =>
                System.Threading.Tasks.Parallel.For(0, parts, i => { run(i); });
            for (int frame = 0; frame < 10; frame++)
            {
                if (frame % 2 == 0)
                {
                    stepper.Step(serial);
                    job.Step(jobbed, parallelFor);
                }
                else
                {
                    float dt = frame % 4 == 1 ? 1f / 30 : 0.05f;
                    stepper.Advance(serial, dt);
                    job.Advance(jobbed, dt, parallelFor);
                }
                most = Math.Max(most, job.Parts);
                same &= job.Count == stepper.Count && job.Stride == stepper.Stride && Bits(job.Poses).SequenceEqual(Bits(stepper.Poses));
                for (int i = 0; i < K; i++)
                    same &= job.GetFlags(i) == stepper.GetFlags(i) && job.GetStatus(i) == stepper.GetStatus(i);
            }
            Console.WriteLine("BatchJob vs BatchStepper, {0} characters x 10 frames, up to {1} parts: {2}", K, most, same ? "the same bits" : "DIFFERENT");
            Check(same && most >= 2, "BatchJob equals BatchStepper");

            int n = job.PrepareStep(jobbed);
            Check(n == job.Parts && n >= 2, "part count");
            Is(Status.InvalidArgument, job.RunPart(n), "a part past the last");
            for (int i = n - 1; i >= 1; i--) Is(Status.Ok, job.RunPart(i), "part " + i);
            Fails(Status.InvalidArgument, "finish before every part ran", delegate { job.Finish(); });
            Is(Status.Ok, job.RunPart(0), "part 0");
            Is(Status.InvalidArgument, job.RunPart(0), "part 0 twice");
            job.Finish();
            stepper.Step(serial);
            Check(Bits(job.Poses).SequenceEqual(Bits(stepper.Poses)), "by hand, the same bits");
            Fails(Status.InvalidArgument, "finish an unprepared job", delegate { job.Finish(); });
            Fails(Status.Busy, "a character held by a prepared job", delegate { job.PrepareStep(jobbed); serial[0].Step(new float[N]); jobbed[0].Step(new float[N]); });
        }
        // Disposed while prepared: the characters are free again.
        jobbed[0].Step(new float[N]);
        foreach (Character c in serial) c.Dispose();
        foreach (Character c in jobbed) c.Dispose();
    }

    static void TestSaveRestore(Model model)
    {
        using (Character a = model.CreateCharacter(21, Convention.Unreal))
        using (Character b = model.CreateCharacter(22, Convention.Unreal))
        {
            float[] cur = Current(a);
            cur[0] += 150.0f; // Unreal: 1.5 m forward along +X, in cm
            a.SetTarget(cur, 1.0f);
            float[] tmp = new float[N];
            for (int k = 0; k < 8; k++) a.Step(tmp);
            byte[] blob = a.SaveState();
            Check(blob.Length > 0, "blob");
            float[] rest = new float[30 * N];
            for (int k = 0; k < 30; k++) a.Step(new Span<float>(rest, k * N, N));
            b.RestoreState(blob);
            float worst = 0;
            for (int k = 0; k < 30; k++)
            {
                b.Step(tmp);
                worst = Math.Max(worst, MaxDiff(tmp, new ReadOnlySpan<float>(rest, k * N, N)));
            }
            Check(worst == 0, "restored character repeats the motion");
        }
    }

    static void TestErrors(Model model, string path)
    {
        // Loading.
        Fails(Status.Io, "load a missing file", delegate { Model.Load("/no/such/file.rsmt"); });
        Fails(Status.NullArgument, "load null", delegate { Model.Load(null); }, true);
        Fails(Status.BundleFormat, "load junk", delegate { Model.LoadFromMemory(new byte[64]); });
        Fails(Status.NullArgument, "load empty memory", delegate { Model.LoadFromMemory(ReadOnlySpan<byte>.Empty); });
        byte[] bytes = File.ReadAllBytes(path);
        using (Model fromMemory = Model.LoadFromMemory(bytes))
            Check(fromMemory.PoseFloats == N, "load from memory");
        Fails(Status.BundleFormat, "load a truncated bundle", delegate { Model.LoadFromMemory(new ReadOnlySpan<byte>(bytes, 0, bytes.Length / 2)); });

        // Model queries.
        Fails(Status.InvalidArgument, "joint name out of range", delegate { model.JointName(100000); });
        Fails(Status.InvalidArgument, "style name out of range", delegate { model.StyleName(100000); });
        Fails(Status.InvalidArgument, "start name out of range", delegate { model.StartName(100000); });

        // Styles.
        Fails(Status.InvalidArgument, "unknown style", delegate { model.BuiltinStyle("no-such-style"); });
        string msg = Library.LastError();
        Check(msg.Contains("no-such-style") && msg.Contains("neutral"), "unknown style message lists the styles: " + msg);
        Fails(Status.NullArgument, "null style name", delegate { model.BuiltinStyle(null); });
        float[] clip = Record(model, 8, 20);
        Fails(Status.InvalidArgument, "too few frames", delegate { model.CreateStyle(new ReadOnlySpan<float>(clip, 0, 3 * N), info.Fps); });
        Fails(Status.InvalidArgument, "empty clip", delegate { model.CreateStyle(ReadOnlySpan<float>.Empty, info.Fps); });
        Fails(Status.InvalidArgument, "negative fps", delegate { model.CreateStyle(clip, -30); });
        Fails(Status.NotFinite, "infinite fps", delegate { model.CreateStyle(clip, float.PositiveInfinity); });
        Fails(Status.InvalidArgument, "unknown convention", delegate { model.CreateStyle(clip, info.Fps, (Convention)7); });
        Fails(Status.WrongSize, "partial pose", delegate { model.CreateStyle(new ReadOnlySpan<float>(clip, 0, clip.Length - 1), info.Fps); }, true);
        float[] nanClip = (float[])clip.Clone();
        nanClip[N + 5] = float.NaN;
        Fails(Status.NotFinite, "NaN in a clip", delegate { model.CreateStyle(nanClip, info.Fps); });

        // Creation.
        var o = new CharacterOptions();
        o.StartName = "jump";
        Fails(Status.InvalidArgument, "unknown start", delegate { model.CreateCharacter(o); });
        Fails(Status.InvalidArgument, "unknown convention", delegate { model.CreateCharacter(1, (Convention)4); });
        o = new CharacterOptions();
        o.NoiseScale = float.NaN;
        Fails(Status.NotFinite, "NaN noise", delegate { model.CreateCharacter(o); });
        o.NoiseScale = -0.5f;
        Fails(Status.InvalidArgument, "negative noise", delegate { model.CreateCharacter(o); });
        o = new CharacterOptions();
        o.History = new float[9 * N];
        Fails(Status.WrongSize, "short history", delegate { model.CreateCharacter(o); });
        o.History = new float[9 * N + 1];
        Fails(Status.WrongSize, "partial history pose", delegate { model.CreateCharacter(o); }, true);
        o = new CharacterOptions();
        o.History = clip;
        o.StartName = "walk";
        Fails(Status.InvalidArgument, "history and start", delegate { model.CreateCharacter(o); });
        o = new CharacterOptions();
        o.History = clip;
        using (Character fromHistory = model.CreateCharacter(o))
            Check(MaxDiff(Current(fromHistory), new ReadOnlySpan<float>(clip, clip.Length - N, N)) <= 1e-4f, "history start");
        Style dead = model.BuiltinStyle("neutral");
        ulong deadId = dead.Id;
        dead.Destroy();
        o = new CharacterOptions();
        o.Style = new Style(deadId);
        Fails(Status.StaleHandle, "dead style", delegate { model.CreateCharacter(o); });
        Fails(Status.StaleHandle, "destroy a dead style", delegate { o.Style.Destroy(); });
        Fails(Status.NullArgument, "null options", delegate { model.CreateCharacter(null); }, true);

        // A character and its twin that never sees the errors.
        Character a = model.CreateCharacter(5, Convention.Unity);
        Character twin = model.CreateCharacter(5, Convention.Unity);
        float[] cur = Current(a);
        Current(twin);
        cur[2] += 1.0f;
        byte[] before = a.SaveState();

        Fails(Status.WrongSize, "short target", delegate { a.SetTarget(new ReadOnlySpan<float>(cur, 0, N - 4), 1); });
        Fails(Status.NullArgument, "empty target", delegate { a.SetTarget(ReadOnlySpan<float>.Empty, 1); });
        float[] nanPose = (float[])cur.Clone();
        nanPose[11] = float.NaN;
        Fails(Status.NotFinite, "NaN target", delegate { a.SetTarget(nanPose, 1); });
        var t = new Target();
        t.Seconds = 1;
        Fails(Status.NotFinite, "NaN target prev", delegate { a.SetTarget(cur, nanPose, t); });
        Fails(Status.WrongSize, "short prev", delegate { a.SetTarget(cur, new ReadOnlySpan<float>(cur, 0, 4), t); }, true);
        Fails(Status.InvalidArgument, "zero seconds", delegate { a.SetTarget(cur, 0); });
        Fails(Status.InvalidArgument, "negative seconds", delegate { a.SetTarget(cur, -2); });
        Fails(Status.NotFinite, "NaN seconds", delegate { a.SetTarget(cur, float.NaN); });
        t.UseRootVelocity = true;
        Fails(Status.InvalidArgument, "velocity and prev", delegate { a.SetTarget(cur, cur, t); });
        t.RootVelocityX = float.PositiveInfinity;
        Fails(Status.NotFinite, "infinite velocity", delegate { a.SetTarget(cur, default(ReadOnlySpan<float>), t); });
        TargetDesc raw = Character.DefaultTargetDesc();
        fixed (float* p = cur)
        {
            raw.Target = p;
            raw.PoseFloats = (uint)N;
            raw.Flags = 0x10;
            Fails(Status.InvalidArgument, "unknown target flags", delegate { a.SetTarget(ref raw); });
            raw.Flags = 0;
            raw.StructSize = 1000;
            Fails(Status.WrongSize, "target struct size", delegate { a.SetTarget(ref raw); });
            raw.StructSize = (uint)sizeof(TargetDesc);
            raw.Target = (float*)((byte*)p + 1);
            Fails(Status.InvalidArgument, "misaligned target", delegate { a.SetTarget(ref raw); });
        }

        int P = 2 * (int)info.PhaseChannels;
        float[] phase = new float[P + 1];
        for (int i = 0; i < phase.Length; i++) phase[i] = 0.25f;
        Fails(Status.WrongSize, "phase size", delegate { a.SetPhase(phase); });
        Fails(Status.NullArgument, "empty phase", delegate { a.SetPhase(ReadOnlySpan<float>.Empty); });
        phase[0] = float.NaN;
        Fails(Status.NotFinite, "NaN phase", delegate { a.SetPhase(new ReadOnlySpan<float>(phase, 0, P)); });
        phase[0] = 0.25f;
        Fails(Status.WrongSize, "short pushed frame", delegate { a.PushFrame(new ReadOnlySpan<float>(cur, 0, N - 1)); });
        Fails(Status.NotFinite, "NaN pushed frame", delegate { a.PushFrame(nanPose); });
        Fails(Status.NullArgument, "empty pushed frame", delegate { a.PushFrame(ReadOnlySpan<float>.Empty); });

        float[] output = new float[N + 1];
        for (int i = 0; i < output.Length; i++) output[i] = -3;
        Fails(Status.WrongSize, "step into a wrong size", delegate { a.Step(output); });
        Fails(Status.NullArgument, "step into nothing", delegate { a.Step(Span<float>.Empty); });
        Fails(Status.NullArgument, "step into a null pointer", delegate { a.Step(IntPtr.Zero, N); });
        Fails(Status.NotFinite, "NaN dt", delegate { a.Advance(float.NaN, new Span<float>(output, 0, N)); });
        Fails(Status.InvalidArgument, "negative dt", delegate { a.Advance(-1, new Span<float>(output, 0, N)); });
        Fails(Status.WrongSize, "advance into a wrong size", delegate { a.Advance(0.1f, new Span<float>(output, 0, N - 1)); });
        bool untouched = true;
        foreach (float v in output) untouched &= v == -3;
        Check(untouched, "outputs untouched on error");
        Fails(Status.WrongSize, "root motion buffer", delegate { a.GetRootMotion(new float[2], Span<float>.Empty); }, true);

        Fails(Status.NullHandle, "null style", delegate { a.SetStyle(null); });
        Fails(Status.StaleHandle, "stale style", delegate { a.SetStyle(new Style(deadId)); });
        Style posing = new Style(model.Id); // a model handle posing as a style
        Fails(Status.WrongHandleKind, "wrong handle kind", delegate { a.SetStyle(posing); });
        posing.Release();
        Fails(Status.InvalidArgument, "style clip fps", delegate { a.SetStyleClip(clip, -1); });
        Fails(Status.WrongSize, "style clip partial pose", delegate { a.SetStyleClip(new ReadOnlySpan<float>(clip, 0, clip.Length - 2), info.Fps); }, true);

        byte[] broken = (byte[])before.Clone();
        Fails(Status.InvalidArgument, "truncated blob", delegate { a.RestoreState(new ReadOnlySpan<byte>(broken, 0, broken.Length - 1)); });
        Fails(Status.NullArgument, "empty blob", delegate { a.RestoreState(ReadOnlySpan<byte>.Empty); });
        broken[broken.Length / 2] ^= 1;
        Fails(Status.InvalidArgument, "damaged blob", delegate { a.RestoreState(broken); });
        broken = (byte[])before.Clone();
        broken[4] = 99;
        Fails(Status.VersionMismatch, "blob version", delegate { a.RestoreState(broken); });

        // Raw calls: the NULL pointers the wrappers never pass.
        ulong h = 5;
        UIntPtr needed = UIntPtr.Zero;
        float[] pose = new float[N];
        fixed (float* p = pose)
        {
            Is(Status.NullArgument, NativeMethods.rsmt_create_character(model.Id, null, &h), "null desc");
            CharacterDesc d = Model.DefaultDesc();
            Is(Status.NullArgument, NativeMethods.rsmt_create_character(model.Id, &d, null), "null out");
            d.StructSize = 12;
            Is(Status.WrongSize, NativeMethods.rsmt_create_character(model.Id, &d, &h), "desc struct size");
            Is(Status.WrongSize, NativeMethods.rsmt_character_desc_default(&d), "desc default struct size");
            Is(Status.NullArgument, NativeMethods.rsmt_character_desc_default(null), "null desc default");
            Is(Status.NullArgument, NativeMethods.rsmt_target_desc_default(null), "null target desc default");
            Is(Status.NullArgument, NativeMethods.rsmt_set_target(a.Id, null), "null target desc");
            Is(Status.NullArgument, NativeMethods.rsmt_set_style_clip(a.Id, null), "null clip");
            Is(Status.NullArgument, NativeMethods.rsmt_create_style(model.Id, null, &h), "null clip");
            Is(Status.NullArgument, NativeMethods.rsmt_get_frames_left(a.Id, null), "null frames");
            Is(Status.NullArgument, NativeMethods.rsmt_get_model_info(model.Id, null), "null info");
            Is(Status.NullArgument, NativeMethods.rsmt_load_model(null, &h), "null path");
            Is(Status.NullArgument, NativeMethods.rsmt_load_default_model(null), "null out");
            Is(Status.NullArgument, NativeMethods.rsmt_save_state(a.Id, null, (UIntPtr)8, &needed), "null blob buffer");
            Is(Status.NullArgument, NativeMethods.rsmt_last_error(null, (UIntPtr)8, &needed), "null message buffer");
            Is(Status.InvalidArgument, NativeMethods.rsmt_step(a.Id, (float*)((byte*)p + 2), (UIntPtr)N, null), "misaligned output");
            Is(Status.NullHandle, NativeMethods.rsmt_step(0, p, (UIntPtr)N, null), "null handle");
            Is(Status.WrongHandleKind, NativeMethods.rsmt_step(model.Id, p, (UIntPtr)N, null), "model as character");
            Is(Status.StaleHandle, NativeMethods.rsmt_step(0x1234567, p, (UIntPtr)N, null), "never issued");
            Is(Status.NullArgument, NativeMethods.rsmt_step_batch(null, (UIntPtr)2, p, (UIntPtr)N, null, null), "null batch");
            Is(Status.Ok, NativeMethods.rsmt_step_batch(null, UIntPtr.Zero, null, UIntPtr.Zero, null, null), "empty batch");
        }
        Check(h == 5, "out-parameters untouched on error");

        // Nothing changed: same state, and the same calls give the same motion.
        byte[] after = a.SaveState();
        Check(after.Length == before.Length && MaxDiffBytes(after, before) == 0, "state unchanged by errors");
        a.SetTarget(cur, 1);
        twin.SetTarget(cur, 1);
        float[] pa = new float[N], pb = new float[N];
        float worst = 0;
        bool sameFlags = true;
        for (int k = 0; k < 35; k++)
        {
            StepFlags fa = a.Step(pa), fb = twin.Step(pb);
            sameFlags &= fa == fb;
            worst = Math.Max(worst, MaxDiff(pa, pb));
        }
        Check(sameFlags && worst == 0, "twin moves identically");

        // Stale handles through every character call.
        Character victim = model.CreateCharacter(6);
        Is(Status.Ok, NativeMethods.rsmt_destroy_character(victim.Id), "destroy behind its back");
        Fails(Status.StaleHandle, "stale Step", delegate { victim.Step(pa); });
        Fails(Status.StaleHandle, "stale Advance", delegate { victim.Advance(0.1f, pa); });
        Fails(Status.StaleHandle, "stale SetTarget", delegate { victim.SetTarget(cur, 1); });
        Fails(Status.StaleHandle, "stale PushFrame", delegate { victim.PushFrame(cur); });
        Fails(Status.StaleHandle, "stale SetPhase", delegate { victim.SetPhase(new ReadOnlySpan<float>(phase, 0, P)); });
        Fails(Status.StaleHandle, "stale SetStyleClip", delegate { victim.SetStyleClip(clip, info.Fps); });
        Fails(Status.StaleHandle, "stale FramesLeft", delegate { Console.Write(victim.FramesLeft > 0 ? "" : ""); });
        Fails(Status.StaleHandle, "stale GetRootMotion", delegate { victim.GetRootMotion(new float[3], new float[4]); });
        Fails(Status.StaleHandle, "stale SaveState", delegate { victim.SaveState(); });
        Fails(Status.StaleHandle, "stale RestoreState", delegate { victim.RestoreState(before); });
        Fails(Status.StaleHandle, "stale Destroy", delegate { victim.Destroy(); });
        Check(victim.IsNull, "destroyed is null");
        a.Dispose();
        twin.Dispose();
    }

    static int MaxDiffBytes(byte[] a, byte[] b)
    {
        int n = 0;
        for (int i = 0; i < a.Length; i++) if (a[i] != b[i]) n++;
        return n;
    }

    // Finalizers run on the finalizer thread while another thread steps a character, and next
    // to DestroyAll: their destroy calls leave the live character alone.
    static void TestFinalizerThread(string path)
    {
        using (Model m = Model.Load(path))
        using (Character kept = m.CreateCharacter(5))
        {
            int failures = 0, steps = 0;
            var worker = new System.Threading.Thread(() =>
            {
                float[] pose = kept.NewPose();
                for (int i = 0; i < 200; i++)
                {
                    try { kept.Step(pose); steps++; }
                    catch (RsmtException) { failures++; }
                }
            });
            worker.Start();
            var leaked = new List<ulong>();
            for (int i = 0; i < 20; i++)
            {
                leaked.Add(MakeGarbage(path));
                GC.Collect();
                GC.WaitForPendingFinalizers();
            }
            worker.Join();
            for (int k = 0; k < 3; k++)
            {
                GC.Collect();
                GC.WaitForPendingFinalizers();
            }
            Check(failures == 0 && steps == 200, "steps beside the finalizer thread: " + failures + " failed");
            int live = 0;
            float[] buf = new float[N];
            foreach (ulong h in leaked)
            {
                fixed (float* p = buf)
                {
                    if (NativeMethods.rsmt_step(h, p, (UIntPtr)N, null) != Status.StaleHandle) live++;
                }
            }
            // Mono scans stacks conservatively: a stale slot may keep the last one alive.
            Check(live <= 1, "finalizers destroyed the dropped characters: " + live + " left");
        }
        MakeGarbage(path);
        Library.DestroyAll();
        GC.Collect();
        GC.WaitForPendingFinalizers();
    }

    static void TestDestroyAll(string path)
    {
        Model m = Model.Load(path);
        Style s = m.BuiltinStyle("neutral");
        Character c = m.CreateCharacter(3);
        c.Step(c.NewPose());
        Library.DestroyAll();
        Fails(Status.StaleHandle, "step after DestroyAll", delegate { c.Step(c.NewPose()); });
        Fails(Status.StaleHandle, "model after DestroyAll", delegate { ModelInfo unused = m.Info; });
        Fails(Status.StaleHandle, "create after DestroyAll", delegate { m.CreateCharacter(); });
        Fails(Status.StaleHandle, "destroy after DestroyAll", delegate { s.Destroy(); });
        c.Dispose(); // stale: ignored
        m.Dispose();
        Check(c.IsNull && m.IsNull && s.IsNull, "all null");
    }

    /// A rig of the model's joints under an extra "root" bone, all bones +Y-pointing with
    /// turned rest frames (so nothing lines up with the model), plus a finger the model lacks.
    static Rig TestRig(Model model, Convention convention)
    {
        var rig = new Rig();
        rig.Convention = convention;
        int[] parents = model.JointParents();
        rig.AddBone("root", -1, 0, 0.38941834f, 0, 0.92106099f, 0, 0, 0);
        for (int j = 0; j < parents.Length; j++)
        {
            float a = 0.3f + 0.1f * j, c = (float)Math.Cos(a / 2), sn = (float)Math.Sin(a / 2);
            rig.AddBone(model.JointName(j), parents[j] + 1, sn, 0, 0, c, 0, j == 0 ? 1.0f : 0.1f, 0);
        }
        rig.AddBone("finger", parents.Length, 0, 0, 0, 1, 0, 0.05f, 0);
        return rig;
    }

    static void TestRetarget(Model model)
    {
        Retarget rt = model.CreateRetarget(TestRig(model, Convention.Unity));
        int K = (int)info.JointCount + 2;
        Check(rt.BoneCount == K && rt.PoseFloats == 10 + 4 * K, "retarget sizes");
        Check(rt.Info.MatchedBones == info.JointCount && rt.HipsBone == 1, "retarget matches");
        Check(Math.Abs(rt.Scale - 1.0f / 0.95f) < 0.05f, "retarget scale " + rt.Scale);
        Check(rt.BoneJoint(0) == -1 && rt.BoneJoint(1) == 0 && rt.BoneJoint(K - 1) == -1, "bone joints");
        Fails(Status.InvalidArgument, "bone out of range", delegate { rt.BoneJoint(K); });
        Fails(Status.InvalidArgument, "negative bone", delegate { rt.BoneJoint(-1); }, true);

        // a plain and a retargeted character, same seed: the rig's poses map back onto the plain one's
        var o = new CharacterOptions();
        o.Seed = 3;
        o.Convention = Convention.Unity;
        Character plain = model.CreateCharacter(o);
        o.Retarget = rt;
        Character rigged = model.CreateCharacter(o);
        Check(rigged.PoseFloats == rt.PoseFloats, "rigged pose floats");
        float[] p = Current(plain);
        float[] r = Current(rigged);
        float[] back = new float[N];
        rt.FromRig(r, back, Convention.Unity);
        Check(MaxDiff(p, back) < 1e-4f, "rest maps back: " + MaxDiff(p, back));
        float[] target = (float[])p.Clone();
        target[2] += 1.5f;
        float[] targetRig = new float[rt.PoseFloats];
        rt.ToRig(target, targetRig, Convention.Unity);
        plain.SetTarget(target, 1.0f);
        rigged.SetTarget(targetRig, 1.0f);
        var batch = new BatchStepper();
        var both = new List<Character> { plain, rigged };
        float worst = 0;
        bool arrived = false;
        for (int f = 0; f < 100 && !arrived; f++)
        {
            batch.Step(both);
            Check(batch.GetFlags(0) == batch.GetFlags(1), "same flags");
            rt.FromRig(batch.GetPose(1), back, Convention.Unity);
            worst = Math.Max(worst, MaxDiff(batch.GetPose(0), back));
            arrived = (batch.GetFlags(0) & StepFlags.Arrived) != 0;
        }
        Check(arrived, "rigged arrival");
        Check(worst < 1e-3f, "rigged transition maps back: " + worst);
        float[] dp = new float[3], dq = new float[4], ep = new float[3], eq = new float[4];
        plain.GetRootMotion(dp, dq);
        rigged.GetRootMotion(ep, eq);
        Check(Math.Abs(ep[2] - dp[2] * rt.Scale) < 1e-4f, "root motion scaled");

        // pushed frames, style clips and histories in the rig
        rigged.PushFrame(targetRig);
        float[] clip = new float[12 * rt.PoseFloats];
        for (int i = 0; i < 12; i++) Array.Copy(targetRig, 0, clip, i * rt.PoseFloats, rt.PoseFloats);
        rigged.SetStyleClip(clip, 30, Convention.Unity, rt);
        Style st = model.CreateStyle(clip, 30, Convention.Unity, rt);
        st.Dispose();
        var ho = new CharacterOptions();
        ho.Convention = Convention.Unity;
        ho.Retarget = rt;
        ho.History = clip;
        Character fromHistory = model.CreateCharacter(ho);
        float[] h = Current(fromHistory);
        Check(MaxDiff(h, targetRig) < 1e-4f, "history in the rig: " + MaxDiff(h, targetRig));

        // errors
        Fails(Status.WrongSize, "model pose into a rigged character", delegate { rigged.PushFrame(p); });
        Fails(Status.WrongSize, "rig clip without its map", delegate { rigged.SetStyleClip(clip, 30, Convention.Unity); }, true);
        Fails(Status.WrongSize, "ToRig sizes", delegate { rt.ToRig(targetRig, targetRig, Convention.Unity); });
        float[] nan = (float[])target.Clone();
        nan[11] = float.NaN;
        Fails(Status.NotFinite, "ToRig NaN", delegate { rt.ToRig(nan, targetRig, Convention.Unity); });
        Fails(Status.InvalidArgument, "ToRig convention", delegate { rt.ToRig(target, targetRig, (Convention)9); });
        var bad = new Rig();
        Fails(Status.InvalidArgument, "empty rig", delegate { model.CreateRetarget(bad); });
        bad.AddBone("b0", -1, 0, 0, 0, 1, 0, 1, 0);
        Fails(Status.InvalidArgument, "rig without hips", delegate { model.CreateRetarget(bad); });
        bad.AddPair(model.JointName(0), "b0");
        Retarget paired = model.CreateRetarget(bad);
        Check(paired.Info.MatchedBones == 1, "explicit pair");
        bad.AddPair("no such joint", "b0");
        Fails(Status.InvalidArgument, "unknown pair joint", delegate { model.CreateRetarget(bad); });
        var nanRig = new Rig();
        nanRig.AddBone(model.JointName(0), -1, 0, 0, 0, float.NaN, 0, 1, 0);
        Fails(Status.NotFinite, "NaN rest rotation", delegate { model.CreateRetarget(nanRig); });
        var cyc = new Rig();
        cyc.AddBone(model.JointName(0), 1, 0, 0, 0, 1, 0, 1, 0);
        cyc.AddBone("b", 0, 0, 0, 0, 1, 0, 1, 0);
        Fails(Status.InvalidArgument, "parent cycle", delegate { model.CreateRetarget(cyc); });
        Check(rt.Reference == Reference.Upright || rt.Reference == Reference.ModelRest, "auto reference " + rt.Reference);
        foreach (Reference want in new[] { Reference.Upright, Reference.ModelRest })
        {
            var chosen = TestRig(model, Convention.Unity);
            chosen.Reference = want;
            Retarget rr = model.CreateRetarget(chosen);
            Check(rr.Reference == want, "reference " + want);
            rr.Dispose();
        }
        var badRef = TestRig(model, Convention.Unity);
        badRef.Reference = (Reference)7;
        Fails(Status.InvalidArgument, "unknown reference", delegate { model.CreateRetarget(badRef); });
        var scaled = TestRig(model, Convention.Unity);
        scaled.Scale = -2;
        Fails(Status.InvalidArgument, "negative scale", delegate { model.CreateRetarget(scaled); });
        Fails(Status.NullArgument, "null rig", delegate { model.CreateRetarget(null); }, true);
        ulong raw = 0;
        Is(Status.NullArgument, NativeMethods.rsmt_create_retarget(model.Id, null, &raw), "raw NULL rig desc");
        RigDesc d = new RigDesc();
        d.StructSize = 4;
        Is(Status.WrongSize, NativeMethods.rsmt_rig_desc_default(&d), "rig desc struct size");
        RetargetInfo ri = new RetargetInfo();
        ri.StructSize = 4;
        Is(Status.WrongSize, NativeMethods.rsmt_get_retarget_info(rt.Id, &ri), "retarget info struct size");
        Model other = Model.Load(modelPath);
        Retarget foreign = other.CreateRetarget(TestRig(other, Convention.Unity));
        var fo = new CharacterOptions();
        fo.Retarget = foreign;
        Fails(Status.InvalidArgument, "retarget of another model", delegate { model.CreateCharacter(fo); });
        // the character keeps the map alive
        rt.Dispose();
        rigged.Step(r);
        Fails(Status.NullHandle, "disposed retarget", delegate { rt.BoneJoint(0); });
        foreign.Dispose();
        other.Dispose();
        paired.Dispose();
        plain.Dispose();
        rigged.Dispose();
        fromHistory.Dispose();
    }

    // ABI 1.4: GetPose, Place, GetArrival, Prepare / PrepareBatch, JointOffsets, ConvertPose, the
    // new ModelInfo fields, zero quaternions and never-issued handles.
    static void TestApi14(Model model)
    {
        Check(info.BundleFormat == 1 || info.BundleFormat == 2, "bundle format " + info.BundleFormat);
        Check(info.Verified <= 1 && info.HasPoseRange <= 1, "verified, has pose range");
        Check(info.BundleFormat == 2 || info.Verified == 0, "format 1 is never verified");
        Check((uint)StepFlags.OutOfRange == NativeMethods.RSMT_FLAG_OUT_OF_RANGE, "OutOfRange flag");

        // GetPose: the newest pose without stepping, equal to the last step's output.
        Character c = model.CreateCharacter(41, Convention.Unreal);
        float[] output = c.NewPose();
        Check(c.Step(output) == StepFlags.Holding, "holding");
        float[] now = c.GetPose();
        Check(now.Length == N && MaxDiff(now, output) == 0, "GetPose equals the last step");
        float[] into = new float[N];
        c.GetPose(into);
        Check(MaxDiff(into, output) == 0, "GetPose into a buffer");
        float[] wrong = new float[N - 1];
        wrong[0] = -7;
        Fails(Status.WrongSize, "GetPose wrong size", delegate { c.GetPose(wrong); });
        Check(wrong[0] == -7, "GetPose output untouched on error");
        Fails(Status.NullArgument, "GetPose into nothing", delegate { c.GetPose(Span<float>.Empty); });

        // Place: the root goes where asked (Unreal: cm, +Z up), facing the heading given.
        float[] spot = { 250, -120, 0 };
        float[] yaw90 = { 0, 0, 0.70710678f, 0.70710678f };
        c.Place(spot, yaw90);
        now = c.GetPose();
        Check(Math.Abs(now[0] - 250) < 1e-3f && Math.Abs(now[1] + 120) < 1e-3f, "placed root " + now[0] + ", " + now[1]);
        Check(Math.Abs(Math.Abs(now[5]) - 0.70710678f) < 1e-4f && Math.Abs(Math.Abs(now[6]) - 0.70710678f) < 1e-4f, "placed heading");
        Check(MaxDiff(new ReadOnlySpan<float>(now, 7, N - 7), new ReadOnlySpan<float>(output, 7, N - 7)) < 1e-4f, "joints unchanged");
        Check(c.Step(output) == StepFlags.Holding && MaxDiff(output, now) == 0, "holds the placed pose");
        Fails(Status.InvalidArgument, "Place zero rotation", delegate { c.Place(spot, new float[4]); });
        Fails(Status.NotFinite, "Place NaN", delegate { c.Place(new float[] { float.NaN, 0, 0 }, yaw90); });
        Fails(Status.WrongSize, "Place short position", delegate { c.Place(new float[2], yaw90); }, true);
        Fails(Status.WrongSize, "Place short rotation", delegate { c.Place(spot, new float[3]); }, true);

        // GetArrival: none before an arrival, then sane residuals; a new target clears it.
        Check(c.GetArrival() == null, "no arrival yet");
        float[] target = (float[])now.Clone();
        target[0] += 80; // 0.8 m forward (Unreal +X)
        c.SetTarget(target, 0.6f);
        Fails(Status.InvalidArgument, "Place with a target pending", delegate { c.Place(spot, yaw90); });
        StepFlags f = c.Step(output);
        Check((f & StepFlags.InTransition) != 0, "in transition");
        Fails(Status.InvalidArgument, "Place mid-transition", delegate { c.Place(spot, yaw90); });
        Check(c.GetArrival() == null, "no arrival mid-transition");
        bool outOfRange = (f & StepFlags.OutOfRange) != 0;
        for (int k = 0; k < 60 && (f & StepFlags.Arrived) == 0; k++)
        {
            f = c.Step(output);
            outOfRange |= (f & StepFlags.OutOfRange) != 0;
        }
        Check((f & StepFlags.Arrived) != 0, "arrived");
        Check(!outOfRange, "never out of range on the fixture");
        Arrival? arrival = c.GetArrival();
        Check(arrival.HasValue, "an arrival");
        if (arrival.HasValue)
        {
            Arrival a = arrival.Value;
            Console.WriteLine("arrival: root {0:G3} m, facing {1:G3} rad, joint {2} {3:G3} rad",
                a.RootDistance, a.FacingError, a.Joint, a.MaxJointAngle);
            Check(a.Arrived == 1 && a.StructSize == sizeof(Arrival), "arrival header");
            Check(AllFinite(new[] { a.RootDistance }) && a.RootDistance >= 0 && a.RootDistance < 5, "root distance " + a.RootDistance);
            Check(a.FacingError >= 0 && a.FacingError <= 3.1416f, "facing error " + a.FacingError);
            Check(a.MaxJointAngle >= 0 && a.MaxJointAngle <= 3.1416f && a.Joint < info.JointCount, "joint angle");
        }
        c.Place(spot, yaw90); // holding again: allowed
        c.SetTarget(target, 0.6f);
        Check(c.GetArrival() == null, "a new target clears the arrival");
        Arrival raw = new Arrival();
        raw.StructSize = 8;
        Is(Status.WrongSize, NativeMethods.rsmt_get_arrival(c.Id, &raw), "arrival struct size");
        Is(Status.NullArgument, NativeMethods.rsmt_get_arrival(c.Id, null), "null arrival");

        // Prepare: a prepared target gives the poses of an unprepared twin.
        Character p = model.CreateCharacter(42, Convention.Unreal);
        Character q = model.CreateCharacter(42, Convention.Unreal);
        p.Prepare(); // nothing pending: nothing to do
        p.Place(spot, yaw90);
        q.Place(spot, yaw90);
        p.SetTarget(target, 0.6f);
        q.SetTarget(target, 0.6f);
        p.Prepare();
        p.Prepare(); // done already
        float[] pp = new float[N], qq = new float[N];
        float worst = 0;
        bool sameFlags = true;
        for (int k = 0; k < 8; k++)
        {
            sameFlags &= p.Step(pp) == q.Step(qq);
            worst = Math.Max(worst, MaxDiff(pp, qq));
        }
        Console.WriteLine("prepared vs unprepared: max |difference| {0:G3} cm", worst);
        Check(sameFlags && worst <= 1e-3f, "prepared equals unprepared (cm): " + worst);

        // PrepareBatch: the same for many characters, with per-character statuses (native units).
        var group = new List<Character> { model.CreateCharacter(43), model.CreateCharacter(43), model.CreateCharacter(44) };
        Character twin = model.CreateCharacter(43);
        float[] start = Current(group[0]);
        start[2] += 1.0f;
        group[0].SetTarget(start, 0.8f);
        group[1].SetTarget(start, 0.8f);
        twin.SetTarget(start, 0.8f);
        Status[] statuses = { Status.Panic, Status.Panic, Status.Panic };
        Character.PrepareBatch(group, statuses);
        Check(statuses[0] == Status.Ok && statuses[1] == Status.Ok && statuses[2] == Status.Ok, "batch statuses");
        Character.PrepareBatch(group);
        Character.PrepareBatch(new List<Character>());
        worst = 0;
        float[] ga = new float[N], gb = new float[N];
        for (int k = 0; k < 8; k++)
        {
            group[0].Step(ga);
            twin.Step(gb);
            worst = Math.Max(worst, MaxDiff(ga, gb));
            group[1].Step(gb);
            worst = Math.Max(worst, MaxDiff(ga, gb));
        }
        Check(worst <= 1e-5f, "batch-prepared equals unprepared: " + worst);
        Fails(Status.WrongSize, "PrepareBatch short statuses", delegate { Character.PrepareBatch(group, new Status[1]); }, true);
        Fails(Status.NullArgument, "PrepareBatch null", delegate { Character.PrepareBatch(null); }, true);
        Is(Status.Ok, NativeMethods.rsmt_destroy_character(group[1].Id), "destroy behind its back");
        Fails(Status.Partial, "PrepareBatch with a stale character", delegate { Character.PrepareBatch(group, statuses); });
        Check(statuses[0] == Status.Ok && statuses[1] == Status.StaleHandle && statuses[2] == Status.Ok, "stale fails alone");
        Fails(Status.StaleHandle, "stale Prepare", delegate { group[1].Prepare(); });
        Fails(Status.StaleHandle, "stale GetPose", delegate { group[1].GetPose(); });
        Fails(Status.StaleHandle, "stale Place", delegate { group[1].Place(spot, yaw90); });
        Fails(Status.StaleHandle, "stale GetArrival", delegate { group[1].GetArrival(); });

        // JointOffsets: 3 per joint, in any convention.
        float[] offsets = model.JointOffsets();
        float[] unity = model.JointOffsets(Convention.Unity);
        float[] unreal = model.JointOffsets(Convention.Unreal);
        Check(offsets.Length == 3 * info.JointCount && unity.Length == offsets.Length && unreal.Length == offsets.Length,
            "offsets length " + offsets.Length);
        bool mirrored = AllFinite(offsets), scaled = true;
        for (int j = 0; j < info.JointCount; j++)
        {
            mirrored &= unity[3 * j] == -offsets[3 * j] && unity[3 * j + 1] == offsets[3 * j + 1] && unity[3 * j + 2] == offsets[3 * j + 2];
            scaled &= Math.Abs(unreal[3 * j + 2] - 100 * offsets[3 * j + 1]) < 1e-3f;
        }
        Check(mirrored && scaled, "offsets in Unity and Unreal");
        Check(offsets[1] > 0, "hips above the root");
        Fails(Status.InvalidArgument, "JointOffsets unknown convention", delegate { model.JointOffsets((Convention)9); });
        UIntPtr needed = UIntPtr.Zero;
        Is(Status.Ok, NativeMethods.rsmt_get_model_joint_offsets(model.Id, 0, null, UIntPtr.Zero, &needed), "offsets size query");
        Check(needed.ToUInt64() == 3 * info.JointCount, "offsets needed");

        // ConvertPose: an Unreal character's pose is its native twin's, converted; and back.
        Character native = model.CreateCharacter(45);
        Character engine = model.CreateCharacter(45, Convention.Unreal);
        float[] pn = Current(native), pu = Current(engine);
        float[] asUnreal = Library.ConvertPose(Convention.Native, Convention.Unreal, pn);
        Check(asUnreal.Length == N && MaxDiff(asUnreal, pu) < 1e-3f, "native to Unreal: " + MaxDiff(asUnreal, pu));
        float[] back = new float[N];
        Library.ConvertPose(Convention.Unreal, Convention.Native, asUnreal, back);
        Check(MaxDiff(back, pn) < 1e-5f, "round trip: " + MaxDiff(back, pn));
        float[] inPlace = (float[])pn.Clone();
        Library.ConvertPose(Convention.Native, Convention.Unity, inPlace, inPlace);
        Library.ConvertPose(Convention.Unity, Convention.Native, inPlace, inPlace);
        Check(MaxDiff(inPlace, pn) < 1e-6f, "in-place round trip");
        Fails(Status.WrongSize, "ConvertPose size", delegate { Library.ConvertPose(Convention.Native, Convention.Unity, new ReadOnlySpan<float>(pn, 0, N - 1)); });
        Fails(Status.InvalidArgument, "ConvertPose convention", delegate { Library.ConvertPose(Convention.Native, (Convention)7, pn); });
        Fails(Status.WrongSize, "ConvertPose output size", delegate { Library.ConvertPose(Convention.Native, Convention.Unity, pn, new float[N - 1]); }, true);
        float[] nanPose = (float[])pn.Clone();
        nanPose[3] = float.NaN;
        Fails(Status.NotFinite, "ConvertPose NaN", delegate { Library.ConvertPose(Convention.Native, Convention.Unity, nanPose); });

        // A zero quaternion in an incoming pose is refused; never-issued handles are stale.
        float[] zeroQuat = (float[])pn.Clone();
        for (int k = 0; k < 4; k++) zeroQuat[10 + 4 * 2 + k] = 0;
        Fails(Status.InvalidArgument, "zero quaternion target", delegate { native.SetTarget(zeroQuat, 1); });
        Check(Library.LastError().Contains("joint 2"), "the message names the joint: " + Library.LastError());
        Fails(Status.InvalidArgument, "zero quaternion pushed frame", delegate { native.PushFrame(zeroQuat); });
        var never = new Character((3UL << 56) | (999UL << 32) | 4242UL, N);
        Fails(Status.StaleHandle, "never-issued GetPose", delegate { never.GetPose(); });
        Fails(Status.StaleHandle, "never-issued Step", delegate { never.Step(output); });
        never.Release();

        // A retargeted character gives its pose in the rig's layout.
        using (Retarget rt = model.CreateRetarget(TestRig(model, Convention.Unity)))
        {
            var o = new CharacterOptions();
            o.Seed = 46;
            o.Convention = Convention.Unreal;
            o.Retarget = rt;
            using (Character rigged = model.CreateCharacter(o))
            {
                float[] rigOut = rigged.NewPose();
                rigged.Step(rigOut);
                float[] rigNow = rigged.GetPose();
                Check(rigNow.Length == rt.PoseFloats && MaxDiff(rigNow, rigOut) == 0, "rigged GetPose");
            }
        }
        foreach (Character x in new[] { c, p, q, twin, native, engine }) x.Dispose();
        foreach (Character x in group) x.Dispose();
    }

    static string modelPath;

    static int Main(string[] args)
    {
        string path = args.Length > 0 ? args[0] : "tests/fixtures/tiny.rsmt";
        modelPath = path;
        PrintLayouts();
        Model model;
        try
        {
            model = Model.Load(path);
        }
        catch (Exception e)
        {
            Console.WriteLine("cannot load {0}: {1}\n0 passed, 1 failed", path, e.Message);
            return 1;
        }
        try
        {
            info = model.Info;
            N = (int)info.PoseFloats;
            TestLibrary();
            TestModelQueries(model);
            TestArrival(model);
            TestStyles(model);
            TestLifetimes(path);
            TestBatch(model);
            TestAdvanceBatch(model);
            TestBatchJob(model);
            TestSaveRestore(model);
            TestErrors(model, path);
            TestRetarget(model);
            TestApi14(model);
            model.Dispose();
            TestFinalizerThread(path);
            TestDestroyAll(path);
        }
        catch (Exception e)
        {
            failed++;
            Console.WriteLine("FAILED: unexpected {0}", e);
        }
        Console.WriteLine("{0} passed, {1} failed", passed, failed);
        return failed == 0 ? 0 : 1;
    }
}
