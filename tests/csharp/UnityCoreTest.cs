// The engine-free half of the Unity package (samples/unity/com.rsmt.transitions/Runtime/Core)
// against the real librsmt (args[0]: tests/fixtures/tiny.rsmt), under mono: the math helpers,
// the root frame (identity by default, scaled characters), a CharacterSet of retargeted
// characters advanced in batches by engine time, compared with characters advanced one by one,
// AdvanceParallel (a batch job's parts on worker threads) against Advance bit for bit,
// the background model load and the skinned-mesh bone collection. Prints "N passed, M failed".

using System;
using System.Collections.Generic;
using System.IO;
using System.Threading;
using Rsmt;
using Rsmt.Unity;

static class UnityCoreTest
{
    static int passed, failed;

    static void Check(bool ok, string what)
    {
        if (ok) { passed++; return; }
        failed++;
        Console.WriteLine("FAILED {0}", what);
    }

    static bool Near(float a, float b, float tol) { return Math.Abs(a - b) <= tol; }

    static void TestMath()
    {
        Quatf a = Quatf.Yaw(0.5f), b = Quatf.Yaw(-1.2f);
        Check(Near((a * b).YawAngle, -0.7f, 1e-5f), "yaw composes");
        Vec3f v = Quatf.Yaw((float)Math.PI / 2).Rotate(new Vec3f(0, 0, 1));
        Check(Near(v.x, 1, 1e-6f) && Near(v.z, 0, 1e-6f), "+90 yaw turns +Z to +X");
        Vec3f r = (a.Inverse * a).Rotate(new Vec3f(1, 2, 3));
        Check(Near(r.x, 1, 1e-5f) && Near(r.y, 2, 1e-5f) && Near(r.z, 3, 1e-5f), "inverse");

        int[] order = RigPose.ParentFirstOrder(new[] { 2, -1, 1, 0 });
        Check(order.Length == 4 && order[0] == 1 && order[1] == 2 && order[2] == 0 && order[3] == 3, "parent-first order");
        bool threw = false;
        try { RigPose.ParentFirstOrder(new[] { 1, 0 }); } catch (RsmtException) { threw = true; }
        Check(threw, "cycle throws");

        RootFrame f = RootFrame.Align(new Vec3f(5, 1, -2), Quatf.Yaw(1.0f), new Vec3f(0.3f, 0, 0.1f), Quatf.Yaw(0.2f));
        Vec3f at = f.ToEngine(new Vec3f(0.3f, 0, 0.1f));
        Check(Near(at.x, 5, 1e-5f) && Near(at.y, 1, 1e-5f) && Near(at.z, -2, 1e-5f), "root frame places the start");
        Check(Near(f.ToEngine(Quatf.Yaw(0.2f)).YawAngle, 1.0f, 1e-5f), "root frame turns the start");
        Vec3f back = f.FromEngine(f.ToEngine(new Vec3f(1, 2, 3)));
        Check(Near(back.x, 1, 1e-5f) && Near(back.y, 2, 1e-5f) && Near(back.z, 3, 1e-5f), "root frame round trip");

        // A frame that was never aligned is the identity, not a zero rotation.
        RootFrame none = default(RootFrame);
        Vec3f same = none.ToEngine(new Vec3f(1, 2, 3));
        Quatf turn = none.FromEngine(Quatf.Yaw(0.3f));
        Check(Near(same.x, 1, 0) && Near(same.y, 2, 0) && Near(same.z, 3, 0) && none.Scale == 1, "default frame keeps positions");
        Check(Near(turn.YawAngle, 0.3f, 1e-6f) && Near(turn.w, (float)Math.Cos(0.15), 1e-6f), "default frame keeps rotations");

        // A character at scale 2: rsmt lengths are half the engine's, in both directions.
        RootFrame s2 = RootFrame.Align(new Vec3f(5, 1, -2), Quatf.Yaw(1.0f), new Vec3f(0.3f, 0, 0.1f), Quatf.Yaw(0.2f), 2f);
        at = s2.ToEngine(new Vec3f(0.3f, 0, 0.1f));
        Check(Near(at.x, 5, 1e-5f) && Near(at.y, 1, 1e-5f) && Near(at.z, -2, 1e-5f), "scaled frame places the start");
        Vec3f step = s2.ToEngine(new Vec3f(0.3f, 0, 1.1f)) - at;
        Check(Near(step.Length, 2, 1e-5f) && Near(s2.DeltaToEngine(new Vec3f(0, 0, 1)).Length, 2, 1e-5f), "a metre of rsmt is two engine units");
        back = s2.FromEngine(s2.ToEngine(new Vec3f(1, 2, 3)));
        Check(Near(back.x, 1, 1e-5f) && Near(back.y, 2, 1e-5f) && Near(back.z, 3, 1e-5f), "scaled round trip");
        Vec3f len = s2.LengthFromEngine(s2.LengthToEngine(new Vec3f(1, 2, 3)));
        Check(Near(s2.LengthToEngine(new Vec3f(0, 1, 0)).y, 2, 0) && Near(len.z, 3, 1e-6f), "bone lengths scale");
        Check(RootFrame.Unaligned(3f).Scale == 3 && RootFrame.Unaligned(0f).Scale == 1, "unaligned scale");

        List<string> bones = RigBones.Collect(new[] { new[] { "hips", null, "spine" }, null, new[] { "spine", "head", "prop" } }, n => n != "prop");
        Check(string.Join(",", bones) == "hips,spine,head", "bones of several skinned meshes: " + string.Join(",", bones));
    }

    /// <summary>
    /// A scaled character does not slide: its hips, placed as RsmtCharacter places them (the
    /// root through the frame, the hips offset scaled by it), stay where the same pose placed
    /// whole through the frame puts them, frame after frame of a transition.
    /// </summary>
    static void TestScaledCharacter(Model model)
    {
        var o = new CharacterOptions();
        o.Convention = Convention.Unity;
        using (Character c = model.CreateCharacter(o))
        {
            float[] pose = c.NewPose();
            c.Step(pose);
            RootFrame f = RootFrame.Align(new Vec3f(2, 0, 3), Quatf.Yaw(0.7f), RigPose.RootPosition(pose), RigPose.RootRotation(pose), 2.5f);
            float[] target = (float[])pose.Clone();
            target[2] += 1.5f;
            c.SetTarget(target, 1.0f);
            float worst = 0, moved = 0;
            Vec3f start = f.ToEngine(RigPose.RootPosition(pose));
            for (int i = 0; i < 30; i++)
            {
                c.Step(pose);
                Vec3f root = RigPose.RootPosition(pose);
                Quatf rot = RigPose.RootRotation(pose).Normalized;
                Vec3f hips = RigPose.HipsPosition(pose);
                Vec3f shown = f.ToEngine(root) + f.ToEngine(rot).Rotate(f.LengthToEngine(hips));
                Vec3f whole = f.ToEngine(root + rot.Rotate(hips));
                worst = Math.Max(worst, (shown - whole).Length);
                moved = (f.ToEngine(root) - start).Length;
            }
            Check(worst < 1e-4f, "scaled hips follow the scaled root: " + worst);
            Check(moved > 0, "the root moved");
        }
    }

    static void TestModelLoad(string path)
    {
        byte[] bytes = File.ReadAllBytes(path);
        var load = new ModelLoad(() => Model.LoadFromMemory(bytes));
        Model m = null;
        Exception error = null;
        bool done = false;
        for (int i = 0; i < 3000 && !done; i++)
        {
            done = load.TryTake(out m, out error);
            if (!done) Thread.Sleep(10);
        }
        Check(done && error == null && m != null && m.Info.Fps > 0, "the model loads on a pool thread: " + error);
        Model again;
        Check(!load.TryTake(out again, out error), "taken once");
        if (m != null) m.Dispose();

        var bad = new ModelLoad(() => Model.LoadFromMemory(new byte[] { 1, 2, 3 }));
        done = false;
        for (int i = 0; i < 3000 && !done; i++)
        {
            done = bad.TryTake(out m, out error);
            if (!done) Thread.Sleep(10);
        }
        Check(done && m == null && error is RsmtException, "a failed load hands over its error: " + error);

        var gone = new ModelLoad(() => Model.LoadFromMemory(bytes));
        gone.Abandon();
        Check(!gone.TryTake(out m, out error), "an abandoned load hands nothing over");
        for (int i = 0; i < 3000 && !gone.IsDone; i++) Thread.Sleep(10);
        Check(gone.IsDone, "the abandoned load finishes");
    }

    static Rig TestRig(Model model)
    {
        // A Unity-Humanoid-named rig would be typical; here the model's names under a root, in
        // other rest frames, as RsmtCharacter builds it from transforms.
        var rig = new Rig();
        rig.Convention = Convention.Unity;
        int[] parents = model.JointParents();
        rig.AddBone("Armature", -1, 0, 0, 0, 1, 0, 0, 0);
        for (int j = 0; j < parents.Length; j++)
        {
            Quatf q = Quatf.Yaw(0.2f * j);
            rig.AddBone(model.JointName(j), parents[j] + 1, q.x, q.y, q.z, q.w, 0, j == 0 ? 0.9f : 0.12f, 0);
        }
        return rig;
    }

    static void TestCharacterSet(Model model)
    {
        Retarget rt = model.CreateRetarget(TestRig(model));
        var set = new CharacterSet();
        var batched = new List<Character>();
        var single = new List<Character>();
        for (int i = 0; i < 3; i++)
        {
            var o = new CharacterOptions();
            o.Convention = Convention.Unity;
            o.Retarget = rt;
            o.Seed = (ulong)i;
            batched.Add(model.CreateCharacter(o));
            single.Add(model.CreateCharacter(o));
            set.Add(batched[i]);
        }
        set.Add(batched[0]); // twice is once
        Check(set.Count == 3, "set count");
        float[] pose = batched[0].NewPose();
        Check(!set.Latest(batched[0], pose) && !set.Sample(batched[0], pose), "nothing before the first advance");
        float[] a = batched[0].NewPose(), b = batched[0].NewPose(), prev = batched[0].NewPose();
        set.Advance(1f / 60);
        for (int i = 0; i < 3; i++) single[i].Advance(1f / 60, b);
        // a target for each, 1 m ahead in rsmt's world, from the newest model frame
        for (int i = 0; i < 3; i++)
        {
            Check(set.Latest(batched[i], pose), "latest " + i);
            pose[2] += 1.0f + i;
            batched[i].SetTarget(pose, 2.0f);
            single[i].SetTarget(pose, 2.0f);
        }
        float[] dts = { 1f / 60, 1f / 144, 0.05f, 1f / 30 };
        float worst = 0;
        for (int f = 0; f < 40; f++)
        {
            float dt = dts[f % dts.Length];
            set.Advance(dt);
            for (int i = 0; i < 3; i++)
            {
                single[i].Advance(dt, b);
                Check(set.Sample(batched[i], a), "sample " + i);
                for (int k = 0; k < a.Length; k++) worst = Math.Max(worst, Math.Abs(a[k] - b[k]));
            }
        }
        Check(worst < 1e-4f, "the batched set shows what single advances show: " + worst);
        set.Sample(batched[0], a);
        set.Advance(float.NaN);
        set.Sample(batched[0], prev);
        bool same = true;
        for (int k = 0; k < a.Length; k++) same &= prev[k] == a[k];
        Check(same, "a NaN dt advances nothing");

        // a failing member is reported, the others advance
        var failures = new List<Status>();
        set.OnFailure = (c, s) => failures.Add(s);
        batched[2].Dispose();
        set.Sample(batched[0], prev);
        set.Advance(0.1f);
        set.Sample(batched[0], a);
        Check(failures.Count == 1 && failures[0] == Status.NullHandle, "failure reported: " + (failures.Count > 0 ? failures[0].ToString() : "none"));
        Check(a[2] != prev[2], "the others advanced");
        set.Remove(batched[2]);
        Check(set.Count == 2, "removed");

        // root-space rotations of a pose, as RsmtCharacter writes them
        int[] parents = new int[rt.BoneCount];
        parents[0] = -1;
        int[] mp = model.JointParents();
        for (int j = 0; j < mp.Length; j++) parents[j + 1] = mp[j] + 1;
        int[] order = RigPose.ParentFirstOrder(parents);
        var rs = new Quatf[rt.BoneCount];
        RigPose.RootSpaceRotations(a, parents, order, rs);
        Quatf chained = RigPose.Local(a, 0).Normalized * RigPose.Local(a, 1).Normalized;
        Check(Near(rs[1].x, chained.x, 1e-6f) && Near(rs[1].w, chained.w, 1e-6f), "root-space rotations chain");
        foreach (Character c in single) c.Dispose();
        batched[0].Dispose();
        batched[1].Dispose();
        rt.Dispose();
    }

    /// <summary>
    /// AdvanceParallel (a batch job's parts on Parallel.For, as RsmtWorld runs them on Unity's
    /// job system) shows what Advance shows, to the bit: 72 retargeted characters, targets
    /// mid-way, an uneven clock.
    /// </summary>
    static void TestCharacterSetParallel(Model model)
    {
        Retarget rt = model.CreateRetarget(TestRig(model));
        var serial = new CharacterSet();
        var parallel = new CharacterSet();
        var a = new List<Character>();
        var b = new List<Character>();
        for (int i = 0; i < 72; i++)
        {
            var o = new CharacterOptions();
            o.Convention = Convention.Unity;
            o.Retarget = rt;
            o.Seed = (ulong)(100 + i);
            a.Add(model.CreateCharacter(o));
            b.Add(model.CreateCharacter(o));
            serial.Add(a[i]);
            parallel.Add(b[i]);
        }
        int most = 0;
        Action<BatchJob, int> runParts = (job, parts) =>
        {
            most = Math.Max(most, parts);
            System.Threading.Tasks.Parallel.For(0, parts, i => { job.RunPart(i); });
        };
        float[] pa = a[0].NewPose(), pb = a[0].NewPose();
        float[] dts = { 1f / 30, 1f / 60, 0.05f, 1f / 144 };
        bool same = true;
        for (int f = 0; f < 16; f++)
        {
            if (f % 8 == 1)
                for (int i = 0; i < 72; i++)
                {
                    if (i % 9 == 8 || !serial.Latest(a[i], pa)) continue;
                    pa[2] += 1.0f + 0.01f * i;
                    a[i].SetTarget(pa, 1.2f);
                    b[i].SetTarget(pa, 1.2f);
                }
            float dt = dts[f % dts.Length];
            serial.Advance(dt);
            parallel.AdvanceParallel(dt, runParts);
            for (int i = 0; i < 72; i++)
            {
                same &= serial.Sample(a[i], pa) && parallel.Sample(b[i], pb);
                for (int k = 0; k < pa.Length; k++) same &= BitConverter.SingleToInt32Bits(pa[k]) == BitConverter.SingleToInt32Bits(pb[k]);
            }
        }
        Check(same && most >= 2, "AdvanceParallel shows Advance's bits (" + most + " parts at most)");
        parallel.DisposeJob();
        foreach (Character c in a) c.Dispose();
        foreach (Character c in b) c.Dispose();
        rt.Dispose();
    }

    static int Main(string[] args)
    {
        string path = args.Length > 0 ? args[0] : "tests/fixtures/tiny.rsmt";
        try
        {
            TestMath();
            using (Model model = Model.Load(path))
            {
                TestCharacterSet(model);
                TestCharacterSetParallel(model);
                TestScaledCharacter(model);
            }
            TestModelLoad(path);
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
