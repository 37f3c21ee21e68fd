extends Node3D
## rsmt demo: the character walks to a new spot near the middle of the floor each time it
## arrives, in the model's next built-in style. The skeleton has no mesh; its bones are drawn
## as lines.

## The model: a bundle copied here (README step 2), e.g. one you trained. It loads as an
## RsmtModel resource (the extension's loader for .rsmt files), so exports carry it. Without it
## the model built into the extension is used, and the label says so: models/default.rsmt
## (20 Bandai Namco styles) when the extension was built with it, else the tiny random test
## model (it moves, but not like a person). An exported game without it is an error.
const BUNDLE := "res://models/default.rsmt"

@onready var skeleton: Skeleton3D = $Character/Skeleton3D
@onready var character: RsmtCharacter = $Character/Skeleton3D/RsmtCharacter
@onready var label: Label = $HUD/Label
@onready var lines: MeshInstance3D = $StickFigure

var styles := PackedStringArray()
var style_index := 0
var mesh := ImmediateMesh.new()
var model_note := BUNDLE


func _ready() -> void:
	var model := _load_model()
	character.model = model
	styles = model.get_style_names()
	character.arrived.connect(_on_arrived)
	lines.mesh = mesh
	skeleton.skeleton_updated.connect(_draw_bones)
	_next_target()


func _load_model() -> RsmtModel:
	if ResourceLoader.exists(BUNDLE):
		var loaded := load(BUNDLE) as RsmtModel
		if loaded != null:
			return loaded
		push_error("%s did not load as an RsmtModel (is the rsmt extension loaded?)" % BUNDLE)
	elif OS.has_feature("template"):
		push_error("%s is not in this export: an export made without the rsmt extension loaded in the editor skips .rsmt files; add *.rsmt to the preset's non-resource filter" % BUNDLE)
	else:
		push_warning("%s not found: using the model built into the extension" % BUNDLE)
	model_note = "the built-in model (no usable %s)" % BUNDLE
	return RsmtModel.new()


func _on_arrived() -> void:
	get_tree().create_timer(0.6).timeout.connect(_next_target)


func _next_target() -> void:
	if styles.size() > 0:
		character.style = styles[style_index % styles.size()]
		style_index += 1
	var here := character.get_root_transform().origin
	var angle := randf() * TAU
	var goal := here + Vector3(cos(angle), 0.0, sin(angle)) * randf_range(1.5, 3.0)
	if goal.length() > 5.0:
		goal = goal.normalized() * 2.0  # head back towards the middle
	# About 1.2 m/s; the model clamps durations outside what it was trained on.
	character.walk_to(goal, maxf(goal.distance_to(here) / 1.2, 0.5))


func _process(_delta: float) -> void:
	label.text = "model: %s   style: %s   frames left: %d   bones driven: %d / %d   characters in RsmtWorld: %d\n%s" % [
		model_note, character.style, character.get_frames_left(), character.get_matched_bone_count(),
		skeleton.get_bone_count(), RsmtWorld.get_character_count(), character.get_last_error()]


func _draw_bones() -> void:
	mesh.clear_surfaces()
	mesh.surface_begin(Mesh.PRIMITIVE_LINES)
	var to_global := skeleton.global_transform
	for bone in skeleton.get_bone_count():
		var parent := skeleton.get_bone_parent(bone)
		if parent >= 0:
			mesh.surface_add_vertex(to_global * skeleton.get_bone_global_pose(parent).origin)
			mesh.surface_add_vertex(to_global * skeleton.get_bone_global_pose(bone).origin)
	mesh.surface_end()
