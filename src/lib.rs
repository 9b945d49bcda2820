//! brickseg: brick/mortar segmentation for a mortar-raking robot, from an Intel RealSense D435.
//!
//! The library holds every stage; the `brickseg` binary (src/main.rs, src/cli/) only parses
//! arguments and wires stages together. The module map, with what each depends on, is in the
//! README. Libraries log through the `tracing` facade; only the binary installs a subscriber.

pub mod adaptive;
pub mod camera;
pub mod capture;
pub mod classify;
pub mod config;
pub mod frame;
pub mod geometry;
pub mod label;
pub mod output;
pub mod pipeline;
pub mod pixel;
pub mod postprocess;
pub mod preprocess;
pub mod score;
pub mod segment;
pub mod source;
pub mod stages;
pub mod synth;
pub mod unet;
