// Declarations of the few UnityEngine types that the Unity package's MonoBehaviours and sample
// use, so that mcs can type-check them here (tests/native/csharp_binding.rs compiles them as a
// library; nothing runs). Signatures follow the UnityEngine API; bodies are never executed.

using System;

namespace UnityEngine
{
    public class Object
    {
        public string name { get { throw new NotSupportedException(); } set { } }
    }

    public class GameObject : Object { }

    public class Component : Object
    {
        public Transform transform { get { throw new NotSupportedException(); } }
        public GameObject gameObject { get { throw new NotSupportedException(); } }
        public T GetComponent<T>() { throw new NotSupportedException(); }
        public T[] GetComponentsInChildren<T>(bool includeInactive) { throw new NotSupportedException(); }
    }

    public class Behaviour : Component
    {
        public bool enabled { get { throw new NotSupportedException(); } set { } }
    }

    public class MonoBehaviour : Behaviour { }

    public class Transform : Component
    {
        public Vector3 position { get { throw new NotSupportedException(); } set { } }
        public Quaternion rotation { get { throw new NotSupportedException(); } set { } }
        public Vector3 lossyScale { get { throw new NotSupportedException(); } }
        public Transform parent { get { throw new NotSupportedException(); } }
        public void SetPositionAndRotation(Vector3 position, Quaternion rotation) { }
        public bool IsChildOf(Transform parent) { throw new NotSupportedException(); }
    }

    public class Renderer : Component { }

    public class SkinnedMeshRenderer : Renderer
    {
        public Transform[] bones { get { throw new NotSupportedException(); } set { } }
        public Transform rootBone { get { throw new NotSupportedException(); } set { } }
    }

    public class Animator : Behaviour
    {
        public bool isHuman { get { throw new NotSupportedException(); } }
        public Transform GetBoneTransform(HumanBodyBones bone) { throw new NotSupportedException(); }
    }

    public enum HumanBodyBones
    {
        Hips, LeftUpperLeg, RightUpperLeg, LeftLowerLeg, RightLowerLeg, LeftFoot, RightFoot,
        Spine, Chest, Neck, Head, LeftShoulder, RightShoulder, LeftUpperArm, RightUpperArm,
        LeftLowerArm, RightLowerArm, LeftHand, RightHand, LeftToes, RightToes, LeftEye, RightEye,
        Jaw, UpperChest = 54, LastBone = 55,
    }

    public class TextAsset : Object
    {
        public byte[] bytes { get { throw new NotSupportedException(); } }
    }

    public struct Vector2
    {
        public float x, y;
        public static Vector2 operator *(Vector2 a, float d) { throw new NotSupportedException(); }
    }

    public struct Vector3
    {
        public float x, y, z;
        public Vector3(float x, float y, float z) { this.x = x; this.y = y; this.z = z; }
        public static Vector3 operator +(Vector3 a, Vector3 b) { throw new NotSupportedException(); }
        public static Vector3 operator -(Vector3 a, Vector3 b) { throw new NotSupportedException(); }
        public static Vector3 operator *(Vector3 a, float d) { throw new NotSupportedException(); }
    }

    public struct Quaternion
    {
        public float x, y, z, w;
        public Quaternion(float x, float y, float z, float w) { this.x = x; this.y = y; this.z = z; this.w = w; }
        public static Quaternion Inverse(Quaternion q) { throw new NotSupportedException(); }
        public static Quaternion operator *(Quaternion a, Quaternion b) { throw new NotSupportedException(); }
        public static Vector3 operator *(Quaternion q, Vector3 v) { throw new NotSupportedException(); }
    }

    public static class Debug
    {
        public static void LogError(object message, Object context) { }
        public static void LogWarning(object message, Object context) { }
    }

    public static class Time
    {
        public static float deltaTime { get { throw new NotSupportedException(); } }
        public static float time { get { throw new NotSupportedException(); } }
    }

    public static class Mathf
    {
        public const float Deg2Rad = 0.0174532924f;
        public const float Rad2Deg = 57.29578f;
        public static float Atan2(float y, float x) { throw new NotSupportedException(); }
    }

    public static class Random
    {
        public static Vector2 insideUnitCircle { get { throw new NotSupportedException(); } }
    }

    public enum KeyCode { Alpha0 = 48, Alpha1 = 49 }

    public static class Input
    {
        public static bool GetKeyDown(KeyCode key) { throw new NotSupportedException(); }
    }

    public enum RuntimeInitializeLoadType { AfterSceneLoad, BeforeSceneLoad, AfterAssembliesLoaded, BeforeSplashScreen, SubsystemRegistration }

    [AttributeUsage(AttributeTargets.Method)]
    public sealed class RuntimeInitializeOnLoadMethodAttribute : Attribute
    {
        public RuntimeInitializeOnLoadMethodAttribute(RuntimeInitializeLoadType loadType) { }
    }

    [AttributeUsage(AttributeTargets.Class)]
    public sealed class DefaultExecutionOrder : Attribute
    {
        public DefaultExecutionOrder(int order) { }
    }

    [AttributeUsage(AttributeTargets.Class)]
    public sealed class AddComponentMenu : Attribute
    {
        public AddComponentMenu(string menuName) { }
    }

    [AttributeUsage(AttributeTargets.Class, AllowMultiple = true)]
    public sealed class RequireComponent : Attribute
    {
        public RequireComponent(Type requiredComponent) { }
    }

    [AttributeUsage(AttributeTargets.Field)]
    public sealed class TooltipAttribute : Attribute
    {
        public TooltipAttribute(string tooltip) { }
    }
}

namespace Unity.Jobs
{
    public interface IJobParallelFor
    {
        void Execute(int index);
    }

    public struct JobHandle
    {
        public void Complete() { }
    }

    public static class IJobParallelForExtensions
    {
        public static JobHandle Schedule<T>(this T jobData, int arrayLength, int innerloopBatchCount,
            JobHandle dependsOn = new JobHandle()) where T : struct, IJobParallelFor
        {
            throw new NotSupportedException();
        }
    }
}
