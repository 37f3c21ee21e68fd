//! A loaded model: the validated bundle plus its checked, dry-run graphs. Immutable and shared
//! (behind `Arc`) by every style and character made from it.

use std::path::Path;
use std::sync::Arc;

use crate::bundle::{Bundle, Manifest};
use crate::error::{Error, Result};
use crate::features::{Layout, TtaTable};
use crate::nets::{Nets, WeightFormat};
use crate::pose_range::PoseRange;
use crate::post::Post;
use crate::skeleton::Skeleton;

/// How a model is loaded. `Default` is the golden path: f32 weights.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ModelOptions {
    /// How the networks hold their weight matrices. [`WeightFormat::F16`] and
    /// [`WeightFormat::Bf16`] halve the weight memory and the bytes a step reads (batch-1 steps
    /// are bound by them); poses then drift from f32's by under 1 cm over 40 frames
    /// (`tests/compact_weights.rs`).
    pub weights: WeightFormat,
}

#[derive(Debug)]
pub struct Model {
    bundle: Bundle,
    options: ModelOptions,
    nets: Arc<Nets>,
    /// The manifest's sizes and skeleton (model units), validated once at load.
    layout: Layout,
    /// The skeleton's post-processing constants.
    post: Post,
    /// Time-to-arrival embeddings of the step's `tta_enc` and `tta_style` inputs, per τ.
    tta: [TtaTable; 2],
    /// The training range of the joint rotations, when the bundle has it.
    pose_range: Option<PoseRange>,
}

impl Model {
    /// Loads the graphs of a validated bundle, checks them against the manifest, and dry-runs
    /// each once. Takes tens to hundreds of milliseconds: load off the game thread.
    pub fn from_bundle(bundle: Bundle) -> Result<Model> {
        Model::from_bundle_with(bundle, ModelOptions::default())
    }

    /// [`Model::from_bundle`] with `options`.
    pub fn from_bundle_with(bundle: Bundle, options: ModelOptions) -> Result<Model> {
        let nets = Nets::from_bundle(&bundle, options.weights)?;
        nets.dry_run(bundle.manifest())?;
        let layout = Layout::new(bundle.manifest())?;
        let pose_range = match bundle.rot_stats() {
            Some(r) => Some(PoseRange::new(&r.mean, &r.range)?),
            None => None,
        };
        Ok(Model {
            bundle,
            options,
            nets: Arc::new(nets),
            post: Post::new(&layout.skel),
            tta: [
                TtaTable::new(layout.enc, layout.tta_max),
                TtaTable::new(layout.style, layout.tta_max),
            ],
            layout,
            pose_range,
        })
    }

    /// [`Bundle::from_bytes`] then [`Model::from_bundle`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Model> {
        Model::from_bytes_with(bytes, ModelOptions::default())
    }

    /// [`Model::from_bytes`] with `options`.
    pub fn from_bytes_with(bytes: &[u8], options: ModelOptions) -> Result<Model> {
        Model::from_bundle_with(Bundle::from_bytes(bytes)?, options)
    }

    /// [`Bundle::from_file`] then [`Model::from_bundle`].
    pub fn from_file(path: impl AsRef<Path>) -> Result<Model> {
        Model::from_file_with(path, ModelOptions::default())
    }

    /// [`Model::from_file`] with `options`.
    pub fn from_file_with(path: impl AsRef<Path>, options: ModelOptions) -> Result<Model> {
        let path = path.as_ref();
        Model::from_bundle_with(Bundle::from_file(path)?, options)
            .map_err(|e| e.context(path.display()))
    }

    /// The model embedded at build time (see [`default_bundle_source`]).
    pub fn load_default() -> Result<Model> {
        Model::load_default_with(ModelOptions::default())
    }

    /// [`Model::load_default`] with `options`.
    pub fn load_default_with(options: ModelOptions) -> Result<Model> {
        let bytes = default_bundle_bytes().ok_or_else(|| {
            Error::Unsupported(
                if cfg!(feature = "embed-default-model") {
                    "no default model was embedded: neither models/default.rsmt nor \
                     tests/fixtures/tiny.rsmt existed at build time; add one and rebuild"
                } else {
                    "this build has no embedded model (cargo feature `embed-default-model` is off)"
                }
                .to_string(),
            )
        })?;
        Model::from_bytes_with(bytes, options).map_err(|e| e.context("embedded default model"))
    }

    pub fn bundle(&self) -> &Bundle {
        &self.bundle
    }

    pub fn options(&self) -> ModelOptions {
        self.options
    }

    pub fn manifest(&self) -> &Manifest {
        self.bundle.manifest()
    }

    pub fn nets(&self) -> &Arc<Nets> {
        &self.nets
    }

    /// The manifest's sizes, durations and skeleton, validated at load.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The model's skeleton (offsets in model units, cm).
    pub fn skeleton(&self) -> &Skeleton {
        &self.layout.skel
    }

    /// The post-processing constants of the skeleton.
    pub fn post(&self) -> &Post {
        &self.post
    }

    /// The joint rotation ranges of the training data, for [`crate::character::StepFlags::OUT_OF_RANGE`]
    /// (`None` for bundles without them).
    pub fn pose_range(&self) -> Option<&PoseRange> {
        self.pose_range.as_ref()
    }

    /// The step's time-to-arrival embeddings: `[tta_enc, tta_style]` (enc and style widths).
    pub fn tta_tables(&self) -> &[TtaTable; 2] {
        &self.tta
    }
}

#[cfg(all(feature = "embed-default-model", rsmt_default_bundle))]
static DEFAULT_BUNDLE: &[u8] = include_bytes!(env!("RSMT_DEFAULT_BUNDLE"));

/// The bytes of the embedded default bundle, if this build has one.
pub fn default_bundle_bytes() -> Option<&'static [u8]> {
    #[cfg(all(feature = "embed-default-model", rsmt_default_bundle))]
    {
        Some(DEFAULT_BUNDLE)
    }
    #[cfg(not(all(feature = "embed-default-model", rsmt_default_bundle)))]
    {
        None
    }
}

/// Where the embedded bundle came from: `"models/default.rsmt"`, `"tests/fixtures/tiny.rsmt"`
/// (the tiny random test model, not for shipping), or `None` when nothing is embedded.
pub fn default_bundle_source() -> Option<&'static str> {
    #[cfg(all(feature = "embed-default-model", rsmt_default_bundle))]
    {
        Some(env!("RSMT_DEFAULT_BUNDLE_SOURCE"))
    }
    #[cfg(not(all(feature = "embed-default-model", rsmt_default_bundle)))]
    {
        None
    }
}

/// The fixture model with its rotation ranges replaced (`None`: without them), for tests of
/// [`crate::character::StepFlags::OUT_OF_RANGE`].
#[cfg(test)]
pub(crate) fn test_fixture_with_range(range: Option<PoseRange>) -> Arc<Model> {
    let mut m = Arc::try_unwrap(test_fixture()).expect("a fresh model");
    m.pose_range = range;
    Arc::new(m)
}

/// The tiny random fixture bundle (`tests/fixtures/tiny.rsmt`), for unit tests.
#[cfg(test)]
pub(crate) fn test_fixture() -> Arc<Model> {
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/tiny.rsmt"
    ))
    .expect("tests/fixtures/tiny.rsmt");
    Arc::new(Model::from_bytes(&bytes).expect("the fixture bundle loads"))
}
