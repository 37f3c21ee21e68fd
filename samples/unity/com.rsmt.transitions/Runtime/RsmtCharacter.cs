// RsmtCharacter: one character on the user's own rig. At Awake it reads the rig's rest pose
// from the bones (an Animator's humanoid bones, or every transform under Root Bone), matches it
// to the model's joints (rsmt's retarget map), and from then on writes the bones in LateUpdate
// from the world's batched steps, interpolated to the render frame, with root motion applied
// to this transform. Poses are in the Unity convention.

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

    [AddComponentMenu("rsmt/Rsmt Character")]
    public sealed class RsmtCharacter : MonoBehaviour
    {
        [Tooltip("A humanoid Animator: its HumanBodyBones are the rig. Its controller should be empty " +
                 "or disabled while rsmt drives the character.")]
        public Animator animator;
        [Tooltip("Without a humanoid Animator: every transform under this one is a rig bone, by name " +
                 "(Mixamo and UE Mannequin names are matched automatically).")]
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
        RootFrame frame;
        bool aligned;

        /// <summary>The native character (null until Start, or when no world is enabled).</summary>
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
            else if (rootBone != null)
            {
                foreach (Transform t in rootBone.GetComponentsInChildren<Transform>(true))
                {
                    list.Add(t);
                    boneNames.Add(t.name);
                }
            }
            else
            {
                Debug.LogError("rsmt: set a humanoid Animator or a Root Bone on " + name, this);
                enabled = false;
                return;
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
            float unit = 1f / transform.lossyScale.x;
            for (int i = 0; i < bones.Length; i++)
            {
                Quaternion pr = parents[i] < 0 ? transform.rotation : bones[parents[i]].rotation;
                Vector3 pp = parents[i] < 0 ? transform.position : bones[parents[i]].position;
                Quaternion r = Quaternion.Inverse(pr) * bones[i].rotation;
                Vector3 o = Quaternion.Inverse(pr) * (bones[i].position - pp) * unit;
                rig.AddBone(names[i], parents[i], r.x, r.y, r.z, r.w, o.x, o.y, o.z);
            }
            foreach (RsmtBonePair p in pairs) rig.AddPair(p.modelJoint, p.rigBone);
            rig.Reference = restReference;
            rootSpace = new Quatf[bones.Length];
        }

        void Start()
        {
            world = RsmtWorld.Instance;
            if (world == null || world.Model == null)
            {
                Debug.LogError("rsmt: no enabled RsmtWorld in the scene", this);
                enabled = false;
                return;
            }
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

        /// <summary>Plans a transition to stand at `worldPosition` facing `worldYawDegrees` in `seconds`.</summary>
        public void MoveTo(Vector3 worldPosition, float worldYawDegrees, float seconds)
        {
            if (character == null || !world.Characters.Latest(character, latest))
                throw new InvalidOperationException("rsmt: the character has not stepped yet");
            Vec3f p = frame.FromEngine(new Vec3f(worldPosition.x, worldPosition.y, worldPosition.z));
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
            float unit = 1f / transform.lossyScale.x;
            Quaternion rootRot = transform.rotation;
            for (int k = 0; k < bones.Length; k++)
            {
                Quaternion pr = parents[k] < 0 ? rootRot : bones[parents[k]].rotation;
                Quaternion l = Quaternion.Inverse(pr) * bones[k].rotation;
                RigPose.SetLocal(pose, k, new Quatf(l.x, l.y, l.z, l.w));
            }
            Transform hp = bones[hips];
            Quaternion hr = parents[hips] < 0 ? rootRot : bones[parents[hips]].rotation;
            Vector3 hpp = parents[hips] < 0 ? transform.position : bones[parents[hips]].position;
            Vector3 h = Quaternion.Inverse(hr) * (hp.position - hpp) * unit;
            RigPose.SetHips(pose, new Vec3f(h.x, h.y, h.z));
            Vector3 tp = transform.position;
            Quaternion tr = transform.rotation;
            RigPose.SetRoot(pose, frame.FromEngine(new Vec3f(tp.x, tp.y, tp.z)),
                            frame.FromEngine(new Quatf(tr.x, tr.y, tr.z, tr.w)));
            character.PushFrame(pose);
        }

        void LateUpdate()
        {
            if (character == null || !world.Characters.Sample(character, world.Alpha, pose)) return;
            if (!aligned)
            {
                Vector3 tp = transform.position;
                Quaternion tr = transform.rotation;
                frame = RootFrame.Align(new Vec3f(tp.x, tp.y, tp.z), new Quatf(tr.x, tr.y, tr.z, tr.w),
                                        RigPose.RootPosition(pose), RigPose.RootRotation(pose));
                aligned = true;
            }
            if (applyRootMotion)
            {
                Vec3f p = frame.ToEngine(RigPose.RootPosition(pose));
                Quatf q = frame.ToEngine(RigPose.RootRotation(pose)).Normalized;
                transform.SetPositionAndRotation(new Vector3(p.x, p.y, p.z), new Quaternion(q.x, q.y, q.z, q.w));
            }
            RigPose.RootSpaceRotations(pose, parents, order, rootSpace);
            Quaternion root = transform.rotation;
            for (int i = 0; i < order.Length; i++)
            {
                int k = order[i];
                Quatf r = rootSpace[k];
                bones[k].rotation = root * new Quaternion(r.x, r.y, r.z, r.w);
            }
            Vec3f hv = RigPose.HipsPosition(pose);
            Vector3 local = new Vector3(hv.x, hv.y, hv.z) * transform.lossyScale.x;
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
