//! `RsmtModel`: a `.rsmt` bundle as a Godot resource.

use std::sync::Arc;

use godot::classes::{FileAccess, IResource, Resource};
use godot::prelude::*;
use rsmt::error::{Error, Result};
use rsmt::model::Model;

/// A motion model (a `.rsmt` bundle). Set `bundle_path` to a `res://` (or `user://`, or
/// absolute) path; leave it empty for the model built into the extension. The file is read
/// through `FileAccess`, so it works from an exported `.pck` too. Loaded on first use and
/// shared by every `RsmtCharacter` that uses this resource.
#[derive(GodotClass)]
#[class(base = Resource, init)]
pub struct RsmtModel {
    /// The bundle file; empty: the model embedded in the extension.
    #[export(file = "*.rsmt")]
    bundle_path: GString,
    /// The loaded model and the path it came from.
    loaded: Option<(GString, Arc<Model>)>,
    base: Base<Resource>,
}

#[godot_api]
impl IResource for RsmtModel {}

#[godot_api]
impl RsmtModel {
    /// The built-in style names, in display order.
    #[func]
    fn get_style_names(&mut self) -> PackedStringArray {
        self.names(|m| m.manifest().styles.clone())
    }
    /// The built-in start clip names.
    #[func]
    fn get_start_names(&mut self) -> PackedStringArray {
        self.names(|m| m.manifest().starts.clone())
    }
    /// The model's joint names (what `RsmtCharacter.bone_map` keys name).
    #[func]
    fn get_joint_names(&mut self) -> PackedStringArray {
        self.names(|m| m.manifest().skeleton.joints.clone())
    }
    /// Model frames per second.
    #[func]
    fn get_fps(&mut self) -> f32 {
        self.model().map(|m| m.manifest().fps).unwrap_or(0.0)
    }
    /// The bundle's licence text (the default model is for non-commercial use only).
    #[func]
    fn get_licence(&mut self) -> GString {
        self.model()
            .map(|m| GString::from(m.manifest().licence.as_str()))
            .unwrap_or_default()
    }
    /// Loads the bundle now (it loads on first use otherwise); false, with the error printed,
    /// when it cannot.
    #[func]
    fn preload(&mut self) -> bool {
        match self.model() {
            Ok(_) => true,
            Err(e) => {
                godot_error!("RsmtModel: {e}");
                false
            }
        }
    }
}

impl RsmtModel {
    /// The model, loaded on first use (again when `bundle_path` changed).
    pub(crate) fn model(&mut self) -> Result<Arc<Model>> {
        if let Some((path, m)) = &self.loaded
            && *path == self.bundle_path
        {
            return Ok(Arc::clone(m));
        }
        let m = Arc::new(load(&self.bundle_path)?);
        self.loaded = Some((self.bundle_path.clone(), Arc::clone(&m)));
        Ok(m)
    }

    fn names(&mut self, f: impl Fn(&Model) -> Vec<String>) -> PackedStringArray {
        match self.model() {
            Ok(m) => f(&m).iter().map(|s| GString::from(s.as_str())).collect(),
            Err(e) => {
                godot_error!("RsmtModel: {e}");
                PackedStringArray::new()
            }
        }
    }
}

fn load(path: &GString) -> Result<Model> {
    if path.is_empty() {
        return Model::load_default();
    }
    if !FileAccess::file_exists(path) {
        return Err(Error::Io(format!("no bundle file at {path}")));
    }
    let bytes = FileAccess::get_file_as_bytes(path);
    if bytes.is_empty() {
        return Err(Error::Io(format!(
            "cannot read {path}: {:?}",
            FileAccess::get_open_error()
        )));
    }
    Model::from_bytes(bytes.as_slice()).map_err(|e| e.context(format!("loading {path}")))
}
