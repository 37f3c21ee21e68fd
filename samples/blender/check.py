"""Blender as the consumer of what `rsmt bake` writes (`.ci/extended blender` runs it):

    blender -b --factory-startup --python samples/blender/check.py -- RSMT_BINARY OUT_DIR

1. Bakes one transition (built-in `walk` start, `old` style, 2 m ahead, seed 0, the embedded
   model) to BVH and to glTF on the model's skeleton, and computes the joints' world positions
   over the clip by forward kinematics of the BVH's own channels (rsmt's poses as written).
2. Builds a Mixamo-named character in Blender: an armature in centimetres (object scale 0.01)
   standing in the bake's first pose, bones rolled every which way (a rest pose unlike the
   model's, whose rest has the spine along +X), with a skinned box per bone, and exports it with
   Blender's glTF exporter; then `rsmt bake --rig` bakes the same transition onto it.
3. Imports each of (a) the BVH, (b) the native glb, (c) the character's glb, and checks the bone
   names, the frame count, the frame rate, and every joint's world position at every frame
   against the forward kinematics: within 1 mm for (a) and (b), within the retarget map's 1 mm
   for (c) (its rig is the model's skeleton in other rest frames).
4. Exports (c) with Blender's FBX exporter and reads the FBX back (bones, frames), and renders
   one still of the character mid-transition with the workbench engine.

Prints one summary line per check and `N passed, 0 failed`; exits non-zero on a failure.
"""
import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import bpy
import numpy
from mathutils import Matrix, Vector

# Debian's Blender 3.4 glTF importer uses numpy.bool, which numpy 1.24 (Debian 12's) removed.
if "bool" not in vars(numpy):
    numpy.bool = numpy.bool_

ARGS = sys.argv[sys.argv.index("--") + 1:]
RSMT, OUT = Path(ARGS[0]).resolve(), Path(ARGS[1]).resolve()
OUT.mkdir(parents=True, exist_ok=True)
BAKE = ["bake", "--start", "walk", "--style", "old", "--seed", "0", "--quiet"]
FPS = 30
TOLERANCE_M = 1e-3

# The default model's joints (Bandai Namco names) as a Mixamo rig names them.
MIXAMO = {
    "Hips": "mixamorig:Hips", "Spine": "mixamorig:Spine", "Chest": "mixamorig:Spine1",
    "Neck": "mixamorig:Neck", "Head": "mixamorig:Head",
    "Shoulder_L": "mixamorig:LeftShoulder", "UpperArm_L": "mixamorig:LeftArm",
    "LowerArm_L": "mixamorig:LeftForeArm", "Hand_L": "mixamorig:LeftHand",
    "Shoulder_R": "mixamorig:RightShoulder", "UpperArm_R": "mixamorig:RightArm",
    "LowerArm_R": "mixamorig:RightForeArm", "Hand_R": "mixamorig:RightHand",
    "UpperLeg_L": "mixamorig:LeftUpLeg", "LowerLeg_L": "mixamorig:LeftLeg",
    "Foot_L": "mixamorig:LeftFoot", "Toes_L": "mixamorig:LeftToeBase",
    "UpperLeg_R": "mixamorig:RightUpLeg", "LowerLeg_R": "mixamorig:RightLeg",
    "Foot_R": "mixamorig:RightFoot", "Toes_R": "mixamorig:RightToeBase",
}

results = []


def check(name, ok, detail):
    results.append(ok)
    print(f"blender {'ok  ' if ok else 'FAIL'} {name}: {detail}", flush=True)


def rsmt(*args):
    subprocess.run([str(RSMT), *BAKE, *args], check=True, cwd=OUT)


# --- forward kinematics of a BVH (rsmt's writer: cm, Y up) -------------------------------------

def read_bvh(path):
    """Joints (names, parents, offsets), channels per joint, frames and frame time."""
    tokens = path.read_text().split()
    names, parents, offsets, channels, stack = [], [], [], [], []
    i, end_site = 0, False
    while tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            i += 2
        elif t == "End":
            end_site = True
            i += 2
        elif t == "{":
            stack.append(-2 if end_site else len(names) - 1)
            i += 1
        elif t == "}":
            if stack.pop() == -2:
                end_site = False
            i += 1
        elif t == "OFFSET":
            if not end_site:
                offsets.append(Vector([float(x) for x in tokens[i + 1:i + 4]]))
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            channels.append(tokens[i + 2:i + 2 + n])
            i += 2 + n
        else:
            i += 1
    frames = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    values = [float(x) for x in tokens[i + 6:]]
    return names, parents, offsets, channels, frames, frame_time, values


def bvh_world_positions(path):
    """Per frame, each joint's world position in metres (Y up), by the file's channels."""
    names, parents, offsets, channels, frames, frame_time, values = read_bvh(path)
    width = sum(len(c) for c in channels)
    out = []
    for f in range(frames):
        row = values[f * width:(f + 1) * width]
        k, rot, pos = 0, [], []
        for j, chans in enumerate(channels):
            local = Matrix.Identity(3)
            t = offsets[j].copy()
            for c in chans:
                v = row[k]
                k += 1
                if c.endswith("position"):
                    t["XYZ".index(c[0])] = v
                else:
                    local = local @ Matrix.Rotation(math.radians(v), 3, c[0])
            if parents[j] < 0:
                rot.append(local)
                pos.append(t)
            else:
                p = parents[j]
                rot.append(rot[p] @ local)
                pos.append(pos[p] + rot[p] @ t)
        out.append({n: p / 100.0 for n, p in zip(names, pos)})
    return names, frames, 1.0 / frame_time, out


def y_up(v):
    """A Blender (Z up) world point in glTF/BVH axes (Y up, +Z front)."""
    return Vector((v.x, v.z, -v.y))


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = FPS
    bpy.context.scene.render.fps_base = 1.0


def armature():
    return next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")


def key_frames(arm):
    """The distinct key frames of the armature's action."""
    act = arm.animation_data.action
    return sorted({round(k.co.x, 3) for fc in act.fcurves for k in fc.keyframe_points})


def world_error(arm, frames0, ref, names):
    """Largest distance (m) over the clip between bone heads and `ref` (model joint -> bone)."""
    worst, where = 0.0, ""
    scene = bpy.context.scene
    for f, want in enumerate(ref):
        scene.frame_set(int(frames0) + f)
        for joint, bone in names.items():
            p = y_up(arm.matrix_world @ arm.pose.bones[bone].head)
            d = (p - want[joint]).length
            if d > worst:
                worst, where = d, f"{bone} at frame {f}"
    return worst, where


# --- 1. the bakes ----------------------------------------------------------------------------

rsmt("--out", "t.bvh")
rsmt("--out", "t.glb")
joints, frames, bvh_fps, ref = bvh_world_positions(OUT / "t.bvh")
check("rsmt bake", frames > 10 and len(joints) == 21,
      f"{frames} frames at {bvh_fps:.3f} fps, {len(joints)} joints")

# --- (a) the BVH -----------------------------------------------------------------------------

reset()
# Debian's Blender 3.4 opens BVH files in mode "rU", which its Python (3.11) no longer has.
import builtins  # noqa: E402
import io_anim_bvh.import_bvh  # noqa: E402
io_anim_bvh.import_bvh.open = lambda f, mode="r", *a, **k: builtins.open(f, mode.replace("U", ""), *a, **k)
bpy.ops.import_anim.bvh(filepath=str(OUT / "t.bvh"), global_scale=0.01, update_scene_fps=True,
                        update_scene_duration=True)
arm = armature()
bones = [b.name for b in arm.data.bones]
scene = bpy.context.scene
check("bvh names", bones == joints, f"{len(bones)} bones, as in the file")
keys = key_frames(arm)
fps = scene.render.fps / scene.render.fps_base
check("bvh frames and fps", len(keys) == frames and keys[-1] - keys[0] == frames - 1 and abs(fps - FPS) < 1e-3,
      f"{len(keys)} keys on frames {keys[0]:g}..{keys[-1]:g}, the scene set to {fps:.4f} fps")
e, where = world_error(arm, keys[0], ref, {j: j for j in joints})
check("bvh joint positions", e < TOLERANCE_M, f"largest error {e * 1000:.3f} mm ({where})")

# --- (b) the glb on the model's skeleton -----------------------------------------------------

reset()
bpy.ops.import_scene.gltf(filepath=str(OUT / "t.glb"))
arm = armature()
bones = [b.name for b in arm.data.bones]
keys = key_frames(arm)
check("glb names", bones == ["root"] + joints, f"root + {len(bones) - 1} joint bones")
check("glb frames and fps", len(keys) == frames and all(abs(k - round(k)) < 1e-3 for k in keys)
      and keys[-1] - keys[0] == frames - 1,
      f"{len(keys)} keys on whole frames {keys[0]:g}..{keys[-1]:g} at {FPS} fps")
e, where = world_error(arm, keys[0], ref, {j: j for j in joints})
check("glb joint positions", e < TOLERANCE_M, f"largest error {e * 1000:.3f} mm ({where})")

# --- (c) a Mixamo-named character made in Blender, baked onto ---------------------------------

native = json.loads((lambda d: d[20:20 + struct.unpack_from("<I", d, 12)[0]])((OUT / "t.glb").read_bytes()))
hips_height = next(n for n in native["nodes"] if n["name"] == "Hips")["translation"][1]
reset()
scene = bpy.context.scene
names, parents, _, _, _, _, _ = read_bvh(OUT / "t.bvh")
# The character stands in the bake's first pose, its hips at the model's rest height (so that
# the retarget map's automatic scale, the rest hip heights' ratio, is 1), at the origin.
# Facing +Z: the left-to-right leg axis turned onto +X (native axes: +X left, +Y up, +Z front).
first = ref[0]
left = first["UpperLeg_L"] - first["UpperLeg_R"]
turn = Matrix.Rotation(-math.atan2(-left.z, left.x), 3, "Y")
hips = first["Hips"]
rest = {j: turn @ (p - hips) + Vector((0, hips_height, 0)) for j, p in first.items()}
adata = bpy.data.armatures.new("Armature")
arm = bpy.data.objects.new("Armature", adata)
scene.collection.objects.link(arm)
arm.scale = (0.01, 0.01, 0.01)
bpy.context.view_layer.objects.active = arm
bpy.ops.object.mode_set(mode="EDIT")
children = {j: [c for c, p in zip(names, parents) if p >= 0 and names[p] == j] for j in names}


def blender_cm(p):
    """A Y-up metre point as Blender armature space in cm (Z up)."""
    return Vector((p.x, -p.z, p.y)) * 100.0


for k, j in enumerate(names):
    b = adata.edit_bones.new(MIXAMO[j])
    b.head = blender_cm(rest[j])
    kids = children[j]
    if len(kids) == 1:
        b.tail = blender_cm(rest[kids[0]])
    else:
        up = rest[j] - rest[names[parents[k]]] if parents[k] >= 0 else Vector((0, 0.1, 0))
        b.tail = blender_cm(rest[j] + up.normalized() * 0.08)
    b.roll = 0.9 * k - 2.0
    if parents[k] >= 0:
        b.parent = adata.edit_bones[MIXAMO[names[parents[k]]]]
end = adata.edit_bones.new("mixamorig:HeadTop_End")
head = adata.edit_bones["mixamorig:Head"]
end.head, end.tail, end.parent = head.tail, head.tail + Vector((0, 0, 8)), head
bpy.ops.object.mode_set(mode="OBJECT")
# A box around each bone, skinned to it alone.
verts, faces, groups = [], [], []
for b in adata.bones:
    if b.name.endswith("_End"):
        continue
    axis = (b.tail_local - b.head_local)
    length = axis.length
    r = max(2.0, min(6.0, 0.18 * length))
    frame = axis.to_track_quat("Z", "Y").to_matrix()
    base = len(verts)
    for z in (0.0, length):
        for x, y in ((-r, -r), (r, -r), (r, r), (-r, r)):
            verts.append(b.head_local + frame @ Vector((x, y, z)))
    faces += [(base + a, base + b_, base + c, base + d) for a, b_, c, d in
              ((0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0))]
    groups.append((b.name, range(base, base + 8)))
mesh = bpy.data.meshes.new("body")
mesh.from_pydata(verts, [], faces)
body = bpy.data.objects.new("body", mesh)
scene.collection.objects.link(body)
body.parent = arm
for bone, idx in groups:
    body.vertex_groups.new(name=bone).add(list(idx), 1.0, "REPLACE")
body.modifiers.new("Armature", "ARMATURE").object = arm
bpy.ops.export_scene.gltf(filepath=str(OUT / "hero.glb"), export_format="GLB", export_animations=False)
rsmt("--rig", "hero.glb", "--out", "onto.glb")

reset()
scene = bpy.context.scene
bpy.ops.import_scene.gltf(filepath=str(OUT / "onto.glb"))
arm = armature()
bones = {b.name for b in arm.data.bones}
keys = key_frames(arm)
check("rig names", set(MIXAMO.values()) | {"mixamorig:HeadTop_End"} == bones,
      f"{len(bones)} Mixamo bones, the character's own")
check("rig frames and fps", len(keys) == frames and keys[-1] - keys[0] == frames - 1,
      f"{len(keys)} keys on frames {keys[0]:g}..{keys[-1]:g} at {FPS} fps")
e, where = world_error(arm, keys[0], ref, MIXAMO)
check("rig joint positions", e < TOLERANCE_M, f"largest error {e * 1000:.3f} mm ({where})")

# --- 4. FBX out, and one still -----------------------------------------------------------------

bpy.ops.export_scene.fbx(filepath=str(OUT / "onto.fbx"), bake_anim=True, add_leaf_bones=False)
# The still: from the side of the path, at three quarters of the clip.
hips_at = []
for f in (0, frames - 1):
    scene.frame_set(int(keys[0]) + f)
    hips_at.append(arm.matrix_world @ arm.pose.bones["mixamorig:Hips"].head)
scene.frame_set(int(keys[0]) + frames * 3 // 4)
target = arm.matrix_world @ arm.pose.bones["mixamorig:Hips"].head
side = (hips_at[1] - hips_at[0]).cross(Vector((0, 0, 1))).normalized()
bpy.ops.mesh.primitive_plane_add(size=12, location=(target.x, target.y, 0))
cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
scene.collection.objects.link(cam)
cam.location = target + side * 4.0 + Vector((0, 0, 0.4))
cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
scene.camera = cam
scene.world = bpy.data.worlds.new("world")
scene.world.color = (0.85, 0.87, 0.9)
next(o for o in scene.objects if o.type == "MESH" and o.parent is not None).color = (0.85, 0.45, 0.2, 1)
scene.render.engine = "BLENDER_WORKBENCH"
scene.display.shading.light = "STUDIO"
scene.display.shading.show_shadows = True
scene.display.shading.color_type = "OBJECT"
scene.render.resolution_x, scene.render.resolution_y = 720, 480
scene.render.image_settings.color_mode = "RGB"
scene.render.image_settings.compression = 100
scene.render.filepath = str(OUT / "still.png")
bpy.ops.render.render(write_still=True)
check("still", (OUT / "still.png").stat().st_size > 10000, f"{OUT / 'still.png'} at frame {scene.frame_current}")

reset()
bpy.ops.import_scene.fbx(filepath=str(OUT / "onto.fbx"))
arm = armature()
fbx_bones = {b.name for b in arm.data.bones}
fbx_keys = key_frames(arm)
check("fbx", fbx_bones == bones and len(fbx_keys) == frames,
      f"{(OUT / 'onto.fbx').stat().st_size // 1024} KiB, {len(fbx_bones)} bones, {len(fbx_keys)} frames read back")

failed = results.count(False)
print(f"{len(results) - failed} passed, {failed} failed", flush=True)
sys.exit(1 if failed else 0)
