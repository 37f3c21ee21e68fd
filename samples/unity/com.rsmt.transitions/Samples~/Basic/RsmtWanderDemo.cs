// Walks the RsmtCharacter on this GameObject between random points around where it started,
// one transition after another, and switches styles with the number keys (1 = first built-in
// style, 2 = second, ...). Add it next to RsmtCharacter; the scene needs one RsmtWorld.

using UnityEngine;
using Rsmt;
using Rsmt.Unity;

[RequireComponent(typeof(RsmtCharacter))]
public sealed class RsmtWanderDemo : MonoBehaviour
{
    public float radius = 3f;
    public float secondsPerTransition = 1.3f;

    RsmtCharacter character;
    Vector3 home;
    float nextAt;

    void Start()
    {
        character = GetComponent<RsmtCharacter>();
        home = transform.position;
        nextAt = Time.time + 0.5f;
    }

    void Update()
    {
        if (character.Character == null) return;
        if (Time.time >= nextAt)
        {
            Vector2 r = Random.insideUnitCircle * radius;
            Vector3 to = home + new Vector3(r.x, 0, r.y);
            Vector3 d = to - transform.position;
            float yaw = Mathf.Atan2(d.x, d.z) * Mathf.Rad2Deg;
            character.MoveTo(to, yaw, secondsPerTransition);
            nextAt = Time.time + secondsPerTransition + 0.3f;
        }
        Model model = RsmtWorld.Instance.Model;
        int styles = (int)model.Info.StyleCount;
        for (int i = 0; i < styles && i < 9; i++)
            if (Input.GetKeyDown(KeyCode.Alpha1 + i))
                character.SetStyle(model.StyleName(i));
    }
}
