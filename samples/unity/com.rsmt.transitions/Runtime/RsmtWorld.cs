// RsmtWorld: owns the rsmt model (loaded on a thread-pool thread; characters wait for it),
// advances every RsmtCharacter by the frame's time in one batch (the library's clock: model
// frames at the model's fps, poses interpolated between them), its parts on Unity's job system
// workers (an IJobParallelFor, without Burst: each part is one call into the library) or in one
// batch call on the main thread, and survives domain reloads (rsmt_destroy_all before scripts
// reload and when play mode starts without a reload).

using System;
using System.Collections.Generic;
using Unity.Jobs;
using UnityEngine;

namespace Rsmt.Unity
{
    [DefaultExecutionOrder(-100)]
    [AddComponentMenu("rsmt/Rsmt World")]
    public sealed class RsmtWorld : MonoBehaviour
    {
        [Tooltip("The .rsmt bundle, renamed to .rsmt.bytes so that Unity imports it as a TextAsset. " +
                 "Leave empty to use the model built into the library (the tiny test model unless the " +
                 "library was built with a trained default).")]
        public TextAsset model;

        [Tooltip("How the networks hold their weight matrices. F16 halves their memory and makes a step " +
                 "of few characters about twice as fast; poses stay within 1 cm of F32's over 40 frames. " +
                 "F32 is the reference.")]
        public Weights weights = Weights.F32;

        [Tooltip("Advance the characters on Unity's job system workers (a batch job's parts as an " +
                 "IJobParallelFor); off: in one batch call on the main thread. The poses are the same " +
                 "to the bit either way.")]
        public bool parallel = true;

        /// <summary>One part of the prepared batch job per index: a managed job (no Burst), one library call each.</summary>
        struct RunParts : IJobParallelFor
        {
            public ulong job;
            public void Execute(int index)
            {
                // A part's failure is its characters', reported by Finish.
                NativeMethods.rsmt_run_job_part(job, (uint)index);
            }
        }

        // Schedules every part and waits for them: the parts are large, one per worker is enough.
        static readonly Action<BatchJob, int> scheduleParts = (job, parts) =>
            new RunParts { job = job.Id }.Schedule(parts, 1).Complete();

        static RsmtWorld instance;
        ModelLoad loading;
        Model loaded;
        readonly CharacterSet characters = new CharacterSet();
        readonly List<RsmtCharacter> members = new List<RsmtCharacter>();
        readonly List<RsmtCharacter> waiting = new List<RsmtCharacter>();

        /// <summary>The active world (the first enabled one), or null.</summary>
        public static RsmtWorld Instance { get { return instance; } }

        /// <summary>The loaded model (null until the load started in OnEnable has finished).</summary>
        public Model Model { get { return loaded; } }

        internal CharacterSet Characters { get { return characters; } }

#if UNITY_EDITOR
        [UnityEditor.InitializeOnLoadMethod]
        static void HookReload()
        {
            UnityEditor.AssemblyReloadEvents.beforeAssemblyReload += Library.DestroyAll;
        }
#endif

        // With "Enter Play Mode Options" and no domain reload, statics survive: start clean.
        [RuntimeInitializeOnLoadMethod(RuntimeInitializeLoadType.SubsystemRegistration)]
        static void ResetStatics()
        {
            instance = null;
            Library.DestroyAll();
        }

        void OnEnable()
        {
            if (instance != null && instance != this)
            {
                Debug.LogError("rsmt: more than one RsmtWorld is enabled; this one is disabled.", this);
                enabled = false;
                return;
            }
            if (!Library.AbiCompatible)
            {
                Debug.LogError("rsmt: the native library's ABI " + Library.AbiVersion.ToString("x") +
                               " does not match these scripts (" + NativeMethods.RSMT_ABI_VERSION.ToString("x") + ")", this);
                enabled = false;
                return;
            }
            // TextAsset.bytes must be read here, on the main thread; the load itself is not.
            byte[] bytes = model == null ? null : model.bytes;
            Weights w = weights;
            loading = new ModelLoad(() => bytes == null ? Model.LoadDefault(w) : Model.LoadFromMemory(bytes, w));
            instance = this;
        }

        // Takes the finished load's model and starts the characters that waited for it.
        void FinishLoad()
        {
            Model m;
            Exception error;
            if (!loading.TryTake(out m, out error)) return;
            loading = null;
            if (error != null)
            {
                Debug.LogError("rsmt: cannot load the model: " + error.Message, this);
                waiting.Clear();
                enabled = false;
                return;
            }
            loaded = m;
            characters.OnFailure = (c, s) => Debug.LogWarning("rsmt: a character did not advance: " + s, this);
            var ready = new List<RsmtCharacter>(waiting);
            waiting.Clear();
            foreach (RsmtCharacter c in ready)
                if (c != null) c.Begin();
        }

        /// <summary>Calls c.Begin() once the model has loaded: now when it has, else from the Update that finishes the load.</summary>
        internal void WhenReady(RsmtCharacter c)
        {
            if (loaded != null) c.Begin();
            else if (!waiting.Contains(c)) waiting.Add(c);
        }

        void OnDisable()
        {
            if (instance != this) return;
            if (loading != null) loading.Abandon();
            loading = null;
            waiting.Clear();
            for (int i = members.Count - 1; i >= 0; i--) members[i].Detach();
            members.Clear();
            characters.DisposeJob();
            if (loaded != null) loaded.Dispose();
            loaded = null;
            instance = null;
        }

        internal void Join(RsmtCharacter c, Character character)
        {
            members.Add(c);
            characters.Add(character);
        }

        internal void Leave(RsmtCharacter c, Character character)
        {
            waiting.Remove(c);
            members.Remove(c);
            if (character != null) characters.Remove(character);
        }

        void Update()
        {
            if (loading != null) FinishLoad();
            if (loaded == null) return;
            if (parallel) characters.AdvanceParallel(Time.deltaTime, scheduleParts);
            else characters.Advance(Time.deltaTime);
        }
    }
}
