//! `RsmtModel`: a `.rsmt` bundle as a Godot resource.

use std::sync::Arc;

use godot::classes::{FileAccess, IResource, Resource};
use godot::prelude::*;
use rsmt::error::{Error, Result};
use rsmt::model::{Model, ModelOptions};
use rsmt::nets::WeightFormat;

/// A motion model (a `.rsmt` bundle). `load("res://x.rsmt")` gives one (RsmtBundleLoader), with
/// the bundle parsed; or set `bundle_path` to a `res://` (or `user://`, or absolute) path, or
/// leave it empty for the model built into the extension. The file is read through
/// `FileAccess`, so it works from an exported `.pck` too (the loader makes exports carry
/// `.rsmt` files). Loaded on first use and shared by every `RsmtCharacter` that uses this
/// resource.
#[derive(GodotClass)]
#[class(base = Resource, init)]
pub struct RsmtModel {
    /// The bundle file; empty: the model embedded in the extension.
    #[export(file = "*.rsmt")]
    bundle_path: GString,
    /// How the networks hold their weight matrices: F32 (the reference), or F16 / BF16 (half
    /// the memory and the bytes a step reads; joints drift from F32's by under 1 cm over 40
    /// frames, F16 the least).
    #[export(enum = (F32 = 0, F16 = 1, BF16 = 2))]
    weights: i32,
    /// The loaded model, and the path and weights it came from.
    loaded: Option<(GString, i32, Arc<Model>)>,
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
    /// A resource for the bundle at `path`, loaded now (RsmtBundleLoader).
    pub(crate) fn from_bundle(path: GString) -> Result<Gd<RsmtModel>> {
        let mut gd = Gd::from_init_fn(|base| RsmtModel {
            bundle_path: path,
            weights: 0,
            loaded: None,
            base,
        });
        gd.bind_mut().model()?;
        Ok(gd)
    }

    /// The model, loaded on first use (again when `bundle_path` or `weights` changed).
    pub(crate) fn model(&mut self) -> Result<Arc<Model>> {
        if let Some((path, weights, m)) = &self.loaded
            && *path == self.bundle_path
            && *weights == self.weights
        {
            return Ok(Arc::clone(m));
        }
        let weights = match self.weights {
            0 => WeightFormat::F32,
            1 => WeightFormat::F16,
            2 => WeightFormat::Bf16,
            w => {
                return Err(Error::InvalidArgument(format!(
                    "weights = {w}: expected 0 (F32), 1 (F16) or 2 (BF16)"
                )));
            }
        };
        let m = Arc::new(load(&self.bundle_path, ModelOptions { weights })?);
        self.loaded = Some((self.bundle_path.clone(), self.weights, Arc::clone(&m)));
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

fn load(path: &GString, options: ModelOptions) -> Result<Model> {
    if path.is_empty() {
        return Model::load_default_with(options);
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
    Model::from_bytes_with(bytes.as_slice(), options)
        .map_err(|e| e.context(format!("loading {path}")))
}
