//! `RsmtBundleLoader`: `.rsmt` files as resources. Godot exports only files it knows as
//! resources (or that match the export preset's non-resource filter), so without a loader an
//! exported game has no bundle; with it, `load("res://x.rsmt")` gives an `RsmtModel` and the
//! export carries the file.

use std::cell::RefCell;

use godot::classes::{IResourceFormatLoader, ResourceFormatLoader, ResourceLoader};
use godot::global::Error as GdError;
use godot::prelude::*;

use super::RsmtModel;

/// The file extension of a bundle, without the dot.
pub const EXTENSION: &str = "rsmt";

/// Whether `path` names a bundle (its extension, any case).
pub fn is_bundle_path(path: &str) -> bool {
    std::path::Path::new(path)
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(EXTENSION))
}

/// Loads `.rsmt` files as `RsmtModel` resources (the bundle parsed at load time, so `preload`
/// and scene loading do it rather than the first frame). A tool class: the editor needs it to
/// list the files as resources and export them.
#[derive(GodotClass)]
#[class(base = ResourceFormatLoader, init, tool)]
pub struct RsmtBundleLoader {
    base: Base<ResourceFormatLoader>,
}

#[godot_api]
impl IResourceFormatLoader for RsmtBundleLoader {
    fn get_recognized_extensions(&self) -> PackedStringArray {
        PackedStringArray::from(&[GString::from(EXTENSION)])
    }

    fn handles_type(&self, type_: StringName) -> bool {
        type_ == StringName::from("RsmtModel") || type_ == StringName::from("Resource")
    }

    fn get_resource_type(&self, path: GString) -> GString {
        if is_bundle_path(&path.to_string()) {
            GString::from("RsmtModel")
        } else {
            GString::new()
        }
    }

    fn load(
        &self,
        path: GString,
        _original_path: GString,
        _use_sub_threads: bool,
        _cache_mode: i32,
    ) -> Variant {
        match RsmtModel::from_bundle(path.clone()) {
            Ok(model) => model.to_variant(),
            Err(e) => {
                godot_error!("RsmtBundleLoader: {path}: {e}");
                GdError::ERR_FILE_CORRUPT.to_variant()
            }
        }
    }
}

thread_local! {
    static LOADER: RefCell<Option<Gd<RsmtBundleLoader>>> = const { RefCell::new(None) };
}

/// Adds the loader to Godot's ResourceLoader (the extension's Scene stage, main thread).
pub fn register() {
    let loader = RsmtBundleLoader::new_gd();
    ResourceLoader::singleton().add_resource_format_loader(&loader);
    LOADER.with(|l| *l.borrow_mut() = Some(loader));
}

/// Removes it again.
pub fn unregister() {
    if let Some(loader) = LOADER.with(|l| l.borrow_mut().take()) {
        ResourceLoader::singleton().remove_resource_format_loader(&loader);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundle_paths() {
        assert!(is_bundle_path("res://models/default.rsmt"));
        assert!(is_bundle_path("user://x.RSMT"));
        assert!(!is_bundle_path("res://models/default.rsmt.import"));
        assert!(!is_bundle_path("res://rsmt"));
        assert!(!is_bundle_path("res://a.tres"));
    }
}
