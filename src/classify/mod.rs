//! The seven classic pixel classifiers of the paper (paper-method.md, "The eight classifiers"
//! minus the UNet): per-pixel features, training data, the models, a lookup-table fast path and
//! a versioned model bundle.
//!
//! Why it is split this way:
//! - [`features`]: a [`FeatureDomain`] (RGB, HSV, RGB-D, HSV-D with raw or plane-relative depth,
//!   colour + texture) turns a colour frame (+ an optional depth plane aligned to colour) into an
//!   `n x d` row-major `f32` matrix. Every value of a pixel's feature row is a function of its
//!   colour and one scalar "extra" (the depth feature or the texture value), which is what makes
//!   the LUT of [`lut`] exact at cell centres.
//! - [`data`]: pixel sampling from masked frames (255 ignored), class balance, the 4:1 split per
//!   recording and the paper's augmentation (flips, contrast, brightness).
//! - [`model`] and its submodules: the [`PixelModel`] trait and the seven models with the paper's
//!   settings. linfa is used where it has the algorithm (naive Bayes, decision tree, SVM, the
//!   neighbour search); QDA, the bagged forest and SAMME AdaBoost are written here
//!   (rust-crates.md 1.4: linfa's forest draws one feature subset per tree, its AdaBoost
//!   resamples instead of weighting, and neither serialises).
//! - [`lut`]: any set of up to eight classifiers compiled into one byte per quantised
//!   (R, G, B, extra) cell, one bit per classifier; the exact models stay the reference.
//! - [`train`]: labelled frames -> split, augmentation, sampling, training, test scores -> a
//!   bundle (the library side of `brickseg train`).
//! - [`bundle`]: a single JSON file with a format name and version, every classifier with its
//!   domain, normalisation and model, training metadata and test scores.

pub mod bundle;
pub mod data;
pub mod features;
pub mod lut;
pub mod model;
pub mod stage;
pub mod train;

use std::path::PathBuf;

use thiserror::Error;

pub use features::{DepthFeature, DepthInput, FeatureDomain, FeatureMatrix};
pub use model::{Classifier, Model, ModelKind, PixelModel, TrainingSet};

/// Errors of the classify module.
#[derive(Debug, Error)]
pub enum ClassifyError {
    #[error("{what}: expected {expected} values, got {got}")]
    Length { what: String, expected: usize, got: usize },
    #[error("{what}: {width}x{height} is not a valid image size")]
    ImageSize { what: String, width: usize, height: usize },
    #[error("feature domain {domain} needs a depth plane aligned to the colour frame, none was given")]
    DepthRequired { domain: String },
    #[error("features: {0}")]
    Preprocess(#[from] crate::preprocess::PreprocessError),
    #[error("feature matrix: value {value} at row {row}, column {col} is not finite")]
    NonFinite { row: usize, col: usize, value: f32 },
    #[error("label {value} at row {row} is neither 0 (mortar) nor 1 (brick)")]
    BadLabel { row: usize, value: u8 },
    #[error("training set holds no pixels")]
    EmptyTrainingSet,
    #[error("training set holds only class {class} ({count} pixels); both brick and mortar are needed")]
    OneClass { class: &'static str, count: usize },
    #[error("model {model} gives no probability")]
    NoProbability { model: String },
    #[error("QDA: covariance of class {class} is singular (not positive definite)")]
    SingularCovariance { class: &'static str },
    #[error("{model}: training failed: {message}")]
    Training { model: String, message: String },
    #[error("{what}: {message}")]
    InvalidParameter { what: String, message: String },
    #[error("LUT: {message}")]
    Lut { message: String },
    #[error("bundle {path}: {problem}")]
    Bundle { path: PathBuf, problem: String },
    #[error(
        "bundle {path}: format version {found} is not supported (this build reads versions 1 to {expected})"
    )]
    BundleVersion { path: PathBuf, found: u32, expected: u32 },
    #[error(
        "{frame} has no depth, but model {model} uses the {domain} domain, which needs it (train colour-only models with --no-depth)"
    )]
    FrameWithoutDepth { frame: String, model: String, domain: String },
    #[error("{path}: {problem}")]
    Photo { path: PathBuf, problem: String },
    #[error(transparent)]
    Image(#[from] crate::capture::images::ImageIoError),
    #[error("colour: {0}")]
    Pixel(#[from] crate::pixel::PixelError),
    #[error("bundle {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T> = std::result::Result<T, ClassifyError>;
