#!/usr/bin/env python3
"""Writes demo.tscn: a floor, a camera, a light and a 1.6 m stick-figure rig in an A-pose with
Godot's humanoid-profile bone names (what Godot's importer gives a rig retargeted with
SkeletonProfileHumanoid), a Root bone on the ground and two finger bones the model lacks.
The model's skeleton differs in names, proportions and rest posture; the retarget map bridges
them. Rest rotations are identity (the offsets carry the posture).

    python3 samples/godot/demo/make_demo_scene.py   # rewrites samples/godot/demo/demo.tscn
"""
import math
import pathlib

A = math.radians(45)  # arms 45 degrees below horizontal (A-pose)


def arm(side):
    s = 1 if side == "Left" else -1  # +X is the character's left (Godot: +Z front, +Y up)
    return [
        (f"{side}Shoulder", "UpperChest", (s * 0.03, 0.10, 0.0)),
        (f"{side}UpperArm", f"{side}Shoulder", (s * 0.13, 0.0, 0.0)),
        (f"{side}LowerArm", f"{side}UpperArm", (s * 0.26 * math.cos(A), -0.26 * math.sin(A), 0.0)),
        (f"{side}Hand", f"{side}LowerArm", (s * 0.25 * math.cos(A), -0.25 * math.sin(A), 0.0)),
        (f"{side}IndexProximal", f"{side}Hand", (s * 0.06 * math.cos(A), -0.06 * math.sin(A), 0.02)),
    ]


def leg(side):
    s = 1 if side == "Left" else -1
    return [
        (f"{side}UpperLeg", "Hips", (s * 0.09, -0.05, 0.0)),
        (f"{side}LowerLeg", f"{side}UpperLeg", (0.0, -0.40, 0.0)),
        (f"{side}Foot", f"{side}LowerLeg", (0.0, -0.38, 0.0)),
        (f"{side}Toes", f"{side}Foot", (0.0, -0.05, 0.12)),
    ]


BONES = [
    ("Root", None, (0.0, 0.0, 0.0)),
    ("Hips", "Root", (0.0, 0.90, 0.0)),
    ("Spine", "Hips", (0.0, 0.10, 0.0)),
    ("Chest", "Spine", (0.0, 0.12, 0.0)),
    ("UpperChest", "Chest", (0.0, 0.12, 0.0)),
    ("Neck", "UpperChest", (0.0, 0.14, 0.0)),
    ("Head", "Neck", (0.0, 0.09, 0.0)),
    *arm("Left"),
    *arm("Right"),
    *leg("Left"),
    *leg("Right"),
]


def f(x):
    return f"{x:.6g}"


def main():
    index = {name: i for i, (name, _, _) in enumerate(BONES)}
    bones = []
    for i, (name, parent, (x, y, z)) in enumerate(BONES):
        p = index[parent] if parent else -1
        bones += [
            f'bones/{i}/name = "{name}"',
            f"bones/{i}/parent = {p}",
            f"bones/{i}/rest = Transform3D(1, 0, 0, 0, 1, 0, 0, 0, 1, {f(x)}, {f(y)}, {f(z)})",
            f"bones/{i}/enabled = true",
            f"bones/{i}/position = Vector3({f(x)}, {f(y)}, {f(z)})",
            f"bones/{i}/rotation = Quaternion(0, 0, 0, 1)",
            f"bones/{i}/scale = Vector3(1, 1, 1)",
        ]
    text = f"""[gd_scene load_steps=5 format=3]

[ext_resource type="Script" path="res://demo/demo.gd" id="1_demo"]

[sub_resource type="PlaneMesh" id="PlaneMesh_floor"]
size = Vector2(40, 40)

[sub_resource type="StandardMaterial3D" id="Material_floor"]
albedo_color = Color(0.35, 0.38, 0.42, 1)

[sub_resource type="StandardMaterial3D" id="Material_lines"]
shading_mode = 0
albedo_color = Color(1, 0.55, 0.1, 1)

[node name="Demo" type="Node3D"]
script = ExtResource("1_demo")

[node name="Floor" type="MeshInstance3D" parent="."]
mesh = SubResource("PlaneMesh_floor")
surface_material_override/0 = SubResource("Material_floor")

[node name="Sun" type="DirectionalLight3D" parent="."]
transform = Transform3D(0.866025, -0.353553, 0.353553, 0, 0.707107, 0.707107, -0.5, -0.612372, 0.612372, 0, 6, 0)

[node name="Camera3D" type="Camera3D" parent="."]
transform = Transform3D(-1, 0, 0, 0, 0.906308, 0.422618, 0, 0.422618, -0.906308, 0, 3.2, -6.5)

[node name="Character" type="Node3D" parent="."]

[node name="Skeleton3D" type="Skeleton3D" parent="Character"]
{chr(10).join(bones)}

[node name="RsmtCharacter" type="RsmtCharacter" parent="Character/Skeleton3D"]

[node name="StickFigure" type="MeshInstance3D" parent="."]
material_override = SubResource("Material_lines")

[node name="HUD" type="CanvasLayer" parent="."]

[node name="Label" type="Label" parent="HUD"]
offset_left = 12.0
offset_top = 8.0
offset_right = 900.0
offset_bottom = 120.0
"""
    out = pathlib.Path(__file__).with_name("demo.tscn")
    out.write_text(text)
    print(f"wrote {out} ({len(BONES)} bones)")


if __name__ == "__main__":
    main()
