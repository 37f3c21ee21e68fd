// RsmtCharacter: one character on the user's own rig. At Awake it reads the rig's rest pose
// from the bones (an Animator's humanoid bones, or the bones of its skinned meshes), and once
// the world's model has loaded it matches them to the model's joints (rsmt's retarget map).
// Each frame, after the world has advanced (execution order), Update takes the pose interpolated
// to the frame time and moves this transform with the root; LateUpdate, after the
// Animator, writes the bones. Poses are in the Unity convention; lengths in rsmt are the rig's
// own (this transform's local units), scaled by the root frame (RootFrame) alone.

using System;
using System.Collections.Generic;
using UnityEngine;

namespace Rsmt.Unity
{
    [Serializable]
    public struct RsmtBonePair
    {
        [Tooltip("A joint of the model (rsmt info lists them).")] public string modelJoint;
        [Tooltip("The bone of this rig it drives (a transform name, or a HumanBodyBones name).")] public string rigBone;
    }

    // After RsmtWorld (-100) has advanced, before default-order scripts and every LateUpdate
    // (cameras following the character see where it is this frame).
    [DefaultExecutionOrder(-50)]
    [AddComponentMenu("rsmt/Rsmt Character")]
    public sealed class RsmtCharacter : MonoBehaviour
    {
        [Tooltip("A humanoid Animator: its HumanBodyBones are the rig. Its controller should be empty " +
                 "or disabled while rsmt drives the character.")]
        public Animator animator;
        [Tooltip("Without a humanoid Animator: the skinned meshes whose bones are the rig (empty: every " +
                 "SkinnedMeshRenderer under this character). Bones are matched by name (Mixamo and UE " +
                 "Mannequin names automatically).")]
        public SkinnedMeshRenderer[] skinnedMeshes = new SkinnedMeshRenderer[0];
        [Tooltip("Optional, without a humanoid Animator: only the skinned meshes' bones under this " +
                 "transform (the armature, say) are rig bones.")]
        public Transform rootBone;
        [Tooltip("A built-in start clip of the model, or empty for its first.")]
        public string startClip = "";
        [Tooltip("A built-in style of the model, or empty for its first.")]
        public string style = "";
        public ulong seed;
        [Tooltip("Move this transform with the character's root (else it animates in place).")]
        public bool applyRootMotion = true;
        [Tooltip("Pairs that override the automatic bone matching.")]
        public RsmtBonePair[] pairs = new RsmtBonePair[0];
        [Tooltip("The model posture the rig's rest (bind) pose is matched against, which sets each bone's roll: Auto picks the nearer; Upright for a T- or A-pose; ModelRest for a rig made from the model's own skeleton.")]
        public Reference restReference = Reference.Auto;

        Transform[] bones;
        string[] names;
        int[] parents;
        int[] order;
        int hips = -1;
        Rig rig;
        Retarget retarget;
        Character character;
        RsmtWorld world;
        float[] pose, latest;
        Quatf[] rootSpace;
        // Unaligned (the rig's scale, no turn) until the first pose places it.
        RootFrame frame = RootFrame.Identity;
        bool aligned, sampled;

        /// <summary>The native character (null until the world's model has loaded, or when no world is enabled).</summary>
        public Character Character { get { return character; } }
        public Retarget Retarget { get { return retarget; } }

        void Awake()
        {
            CaptureRig();
        }

        void CaptureRig()
        {
            var list = new List<Transform>();
            var boneNames = new List<string>();
            if (animator != null && animator.isHuman)
            {
                foreach (HumanBodyBones b in Enum.GetValues(typeof(HumanBodyBones)))
                {
                    if (b == HumanBodyBones.LastBone) continue;
                    Transform t = animator.GetBoneTransform(b);
                    if (t == null) continue;
                    list.Add(t);
                    boneNames.Add(b.ToString());
                }
            }
            else
            {
                SkinnedMeshRenderer[] meshes = skinnedMeshes != null && skinnedMeshes.Length > 0
                    ? skinnedMeshes : GetComponentsInChildren<SkinnedMeshRenderer>(true);
                var lists = new List<Transform[]>();
                foreach (SkinnedMeshRenderer m in meshes)
                    if (m != null) lists.Add(m.bones);
                Transform under = rootBone;
                foreach (Transform t in RigBones.Collect(lists, b => under == null || b.IsChildOf(under)))
                {
                    list.Add(t);
                    boneNames.Add(t.name);
                }
                if (list.Count == 0)
                {
                    Debug.LogError("rsmt: set a humanoid Animator, or give " + name + " a SkinnedMeshRenderer with bones", this);
                    enabled = false;
                    return;
                }
            }
            bones = list.ToArray();
            names = boneNames.ToArray();
            parents = new int[bones.Length];
            var index = new Dictionary<Transform, int>();
            for (int i = 0; i < bones.Length; i++) index[bones[i]] = i;
            for (int i = 0; i < bones.Length; i++)
            {
                parents[i] = -1;
                for (Transform p = bones[i].parent; p != null && p != transform; p = p.parent)
                {
                    int j;
                    if (index.TryGetValue(p, out j)) { parents[i] = j; break; }
                }
            }
            order = RigPose.ParentFirstOrder(parents);
            rig = new Rig();
            rig.Convention = Convention.Unity;
            frame = RootFrame.Unaligned(transform.lossyScale.x);
            for (int i = 0; i < bones.Length; i++)
            {
                Quaternion pr = parents[i] < 0 ? transform.rotation : bones[parents[i]].rotation;
                Vector3 pp = parents[i] < 0 ? transform.position : bones[parents[i]].position;
                Quaternion r = Quaternion.Inverse(pr) * bones[i].rotation;
                Vec3f o = frame.LengthFromEngine(Vec(Quaternion.Inverse(pr) * (bones[i].position - pp)));
                rig.AddBone(names[i], parents[i], r.x, r.y, r.z, r.w, o.x, o.y, o.z);
            }
            foreach (RsmtBonePair p in pairs) rig.AddPair(p.modelJoint, p.rigBone);
            rig.Reference = restReference;
            rootSpace = new Quatf[bones.Length];
        }

        static Vec3f Vec(Vector3 v) { return new Vec3f(v.x, v.y, v.z); }
        static Vector3 Vec(Vec3f v) { return new Vector3(v.x, v.y, v.z); }
        static Quatf Quat(Quaternion q) { return new Quatf(q.x, q.y, q.z, q.w); }
        static Quaternion Quat(Quatf q) { return new Quaternion(q.x, q.y, q.z, q.w); }

        void Start()
        {
            world = RsmtWorld.Instance;
            if (world == null)
            {
                Debug.LogError("rsmt: no enabled RsmtWorld in the scene", this);
                enabled = false;
                return;
            }
            world.WhenReady(this);
        }

        /// <summary>Creates the character (RsmtWorld calls it once its model has loaded).</summary>
        internal void Begin()
        {
            if (rig == null || character != null) return;
            try
            {
                retarget = world.Model.CreateRetarget(rig);
                var o = new CharacterOptions();
                o.Convention = Convention.Unity;
                o.Retarget = retarget;
                o.Seed = seed;
                if (!string.IsNullOrEmpty(startClip)) o.StartName = startClip;
                character = world.Model.CreateCharacter(o);
                if (!string.IsNullOrEmpty(style))
                {
                    using (Style s = world.Model.BuiltinStyle(style)) character.SetStyle(s);
                }
            }
            catch (RsmtException e)
            {
                Debug.LogError("rsmt: " + name + ": " + e.Message, this);
                Detach();
                enabled = false;
                return;
            }
            hips = retarget.HipsBone;
            pose = character.NewPose();
            latest = character.NewPose();
            world.Join(this, character);
        }

        // Places rsmt's world so that the first pose stands where this transform is.
        bool EnsureAligned()
        {
            if (aligned) return true;
            if (character == null || !world.Characters.Latest(character, latest)) return false;
            frame = RootFrame.Align(Vec(transform.position), Quat(transform.rotation),
                                    RigPose.RootPosition(latest), RigPose.RootRotation(latest), frame.Scale);
            aligned = true;
            return true;
        }

        /// <summary>Plans a transition to stand at `worldPosition` facing `worldYawDegrees` in `seconds`.</summary>
        public void MoveTo(Vector3 worldPosition, float worldYawDegrees, float seconds)
        {
            if (!EnsureAligned() || !world.Characters.Latest(character, latest))
                throw new InvalidOperationException("rsmt: the character has not advanced yet");
            Vec3f p = frame.FromEngine(Vec(worldPosition));
            p.y = RigPose.RootPosition(latest).y;
            Quatf q = frame.FromEngine(Quatf.Yaw(worldYawDegrees * Mathf.Deg2Rad));
            RigPose.SetRoot(latest, p, q);
            character.SetTarget(latest, seconds);
        }

        /// <summary>Plans a transition to a full rig pose (Unity convention, rsmt's world).</summary>
        public void SetTargetPose(float[] rigPose, float seconds) { character.SetTarget(rigPose, seconds); }

        /// <summary>Attaches a built-in style by name.</summary>
        public void SetStyle(string styleName)
        {
            using (Style s = world.Model.BuiltinStyle(styleName)) character.SetStyle(s);
        }

        /// <summary>
        /// Hands the bones' current pose (animated by something else this frame) to the
        /// character's history; the character then holds it until the next target.
        /// </summary>
        public void PushCurrentBones()
        {
            if (!EnsureAligned())
                throw new InvalidOperationException("rsmt: the character has not advanced yet");
            Quaternion rootRot = transform.rotation;
            for (int k = 0; k < bones.Length; k++)
            {
                Quaternion pr = parents[k] < 0 ? rootRot : bones[parents[k]].rotation;
                RigPose.SetLocal(pose, k, Quat(Quaternion.Inverse(pr) * bones[k].rotation));
            }
            Transform hp = bones[hips];
            Quaternion hr = parents[hips] < 0 ? rootRot : bones[parents[hips]].rotation;
            Vector3 hpp = parents[hips] < 0 ? transform.position : bones[parents[hips]].position;
            RigPose.SetHips(pose, frame.LengthFromEngine(Vec(Quaternion.Inverse(hr) * (hp.position - hpp))));
            RigPose.SetRoot(pose, frame.FromEngine(Vec(transform.position)), frame.FromEngine(Quat(rootRot)));
            character.PushFrame(pose);
        }

        void Update()
        {
            sampled = character != null && world.Characters.Sample(character, pose) && EnsureAligned();
            if (!sampled || !applyRootMotion) return;
            Vec3f p = frame.ToEngine(RigPose.RootPosition(pose));
            Quatf q = frame.ToEngine(RigPose.RootRotation(pose)).Normalized;
            transform.SetPositionAndRotation(Vec(p), Quat(q));
        }

        void LateUpdate()
        {
            if (!sampled) return;
            RigPose.RootSpaceRotations(pose, parents, order, rootSpace);
            Quaternion root = transform.rotation;
            for (int i = 0; i < order.Length; i++)
            {
                int k = order[i];
                bones[k].rotation = root * Quat(rootSpace[k]);
            }
            Vector3 local = Vec(frame.LengthToEngine(RigPose.HipsPosition(pose)));
            if (parents[hips] < 0)
                bones[hips].position = transform.position + root * local;
            else
            {
                Transform pt = bones[parents[hips]];
                bones[hips].position = pt.position + pt.rotation * local;
            }
        }

        internal void Detach()
        {
            if (world != null) world.Leave(this, character);
            if (character != null) character.Dispose();
            if (retarget != null) retarget.Dispose();
            character = null;
            retarget = null;
        }

        void OnDestroy() { Detach(); }
    }
}
