//! The per-mask post-processing step: closing, island removal, hole filling (paper step 4).
//!
//! The order is the paper's (and the reference chain `mask_*_chain_close_rect5_A*.npy`): close
//! first, so gaps inside bricks shut before small pieces are counted; then drop brick islands
//! below the area threshold; then fill mortar holes below the hole threshold, on what is left.
//!
//! The paper gives no kernel size or thresholds. The defaults are those of the reference chain
//! (`shared/reference/README.md`: rect 5x5, A = 500): at the working distance (~180 mm, fx ~600)
//! a brick face is ~230x65 px (~15,000 px), so 500 px is well below any real brick and above the
//! speckle a pixel-wise classifier leaves.
//!
//! A [`Postprocessor`] owns its workspaces, so after the first frame of a size it allocates
//! nothing.

use serde::{Deserialize, Serialize};

use super::components::{FilterReport, Target};
use super::morphology::{KernelShape, MorphWorkspace, StructuringElement};
use super::runs::RunWorkspace;
use super::{PostprocessError, check_binary, check_len};

/// Largest kernel accepted. Mortar joints are 8-14 px wide at the working distance
/// (reference scene); a closing kernel near 100 px would erase whole courses, so anything above
/// this is a typo, not a setting.
pub const MAX_KERNEL_SIZE: usize = 101;

/// Settings of the post-processing step, as read from a config file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PostprocessConfig {
    /// Shape of the closing kernel.
    #[serde(default = "default_kernel")]
    pub kernel: KernelShape,
    /// Side of the closing kernel in pixels: odd, 1..=[`MAX_KERNEL_SIZE`]; 1 = no closing.
    #[serde(default = "default_kernel_size")]
    pub kernel_size: usize,
    /// Brick components with fewer pixels are removed (one of exactly this size stays); 0 or 1
    /// disables the filter.
    #[serde(default = "default_area")]
    pub min_island_area: u32,
    /// Mortar components (holes) with fewer pixels are filled; 0 or 1 disables the filter.
    #[serde(default = "default_area")]
    pub min_hole_area: u32,
}

fn default_kernel() -> KernelShape {
    KernelShape::Rect
}

/// Reference chain's kernel size (`mask_*_chain_close_rect5_*`).
fn default_kernel_size() -> usize {
    5
}

/// Reference chain's larger area threshold (A = 500).
fn default_area() -> u32 {
    500
}

impl Default for PostprocessConfig {
    fn default() -> Self {
        PostprocessConfig {
            kernel: default_kernel(),
            kernel_size: default_kernel_size(),
            min_island_area: default_area(),
            min_hole_area: default_area(),
        }
    }
}

impl PostprocessConfig {
    /// Parses a TOML document (unknown keys are errors).
    pub fn from_toml_str(text: &str) -> Result<Self, PostprocessError> {
        let c: PostprocessConfig = toml::from_str(text).map_err(|e| PostprocessError::Config {
            what: "post-processing config".to_string(),
            reason: e.to_string(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Checks the values and builds the structuring element.
    pub fn validate(&self) -> Result<StructuringElement, PostprocessError> {
        if self.kernel_size > MAX_KERNEL_SIZE {
            return Err(PostprocessError::Config {
                what: "kernel_size".to_string(),
                reason: format!("{} is larger than the maximum {MAX_KERNEL_SIZE}", self.kernel_size),
            });
        }
        StructuringElement::new(self.kernel, self.kernel_size).map_err(|_| PostprocessError::KernelSize {
            what: "post-processing closing",
            size: self.kernel_size,
        })
    }
}

/// What one call of the step did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PostprocessReport {
    pub islands: FilterReport,
    pub holes: FilterReport,
}

/// Closing + island removal + hole filling, with its own reusable buffers.
#[derive(Debug, Clone)]
pub struct Postprocessor {
    config: PostprocessConfig,
    se: StructuringElement,
    morph: MorphWorkspace,
    runs: RunWorkspace,
}

impl Postprocessor {
    /// Validates `config` and prepares the step.
    pub fn new(config: PostprocessConfig) -> Result<Self, PostprocessError> {
        let se = config.validate()?;
        Ok(Postprocessor { config, se, morph: MorphWorkspace::new(), runs: RunWorkspace::new() })
    }

    pub fn config(&self) -> &PostprocessConfig {
        &self.config
    }

    /// Post-processes the 0/1 mask `input` into `output`.
    pub fn process(
        &mut self,
        width: usize,
        height: usize,
        input: &[u8],
        output: &mut [u8],
    ) -> Result<PostprocessReport, PostprocessError> {
        check_len("post-processing input", input.len(), width, height)?;
        check_len("post-processing output", output.len(), width, height)?;
        output.copy_from_slice(input);
        self.process_in_place(width, height, output)
    }

    /// Post-processes the 0/1 mask in place.
    pub fn process_in_place(
        &mut self,
        width: usize,
        height: usize,
        mask: &mut [u8],
    ) -> Result<PostprocessReport, PostprocessError> {
        // Checked once here. The whole step then runs on the packed rows: pack, close, drop
        // islands, fill holes (run-based filters, `runs`), unpack.
        check_binary("post-processing input", width, height, mask)?;
        self.morph.pack(width, height, mask);
        if self.config.kernel_size > 1 {
            self.morph.close_packed_a(&self.se);
        }
        let bits = self.morph.packed_mut();
        let islands =
            self.runs.filter_packed(bits, width, height, self.config.min_island_area, Target::Brick);
        let holes = self.runs.filter_packed(bits, width, height, self.config.min_hole_area, Target::Mortar);
        self.morph.unpack(mask);
        Ok(PostprocessReport { islands, holes })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_parses_defaults_and_rejects_unknown_and_even() {
        let c = PostprocessConfig::from_toml_str("").unwrap();
        assert_eq!(c, PostprocessConfig::default());
        let c =
            PostprocessConfig::from_toml_str("kernel = \"ellipse\"\nkernel_size = 7\nmin_island_area = 50")
                .unwrap();
        assert_eq!(
            (c.kernel, c.kernel_size, c.min_island_area, c.min_hole_area),
            (KernelShape::Ellipse, 7, 50, 500)
        );
        let e = PostprocessConfig::from_toml_str("kernel_sise = 5").unwrap_err();
        assert!(e.to_string().contains("kernel_sise"), "{e}");
        let e = PostprocessConfig::from_toml_str("kernel_size = 4").unwrap_err();
        assert_eq!(e, PostprocessError::KernelSize { what: "post-processing closing", size: 4 });
        assert!(PostprocessConfig::from_toml_str("kernel_size = 103").is_err());
        assert!(PostprocessConfig::from_toml_str("kernel = \"disc\"").is_err());
    }

    #[test]
    fn step_closes_then_removes_then_fills() {
        // 12x8 brick with a 1-px crack (closed by 3x3), a 2-px island far away (removed with
        // A = 3) and a 3x3 hole (9 px, filled with A = 10; a 3x3 closing cannot shut it). Kept
        // 2 px off the border: a 1-px gap to the border would close too (outside is neutral).
        let (w, h) = (22, 12);
        let mut m = vec![0u8; w * h];
        for y in 2..10 {
            for x in 2..14 {
                m[y * w + x] = 1;
            }
        }
        for y in 2..10 {
            m[y * w + 4] = 0; // crack
        }
        for y in 5..8 {
            for x in 8..11 {
                m[y * w + x] = 0; // hole
            }
        }
        m[3 * w + 19] = 1;
        m[4 * w + 19] = 1; // island
        let cfg = PostprocessConfig {
            kernel: KernelShape::Rect,
            kernel_size: 3,
            min_island_area: 3,
            min_hole_area: 10,
        };
        let mut p = Postprocessor::new(cfg).unwrap();
        let mut out = vec![0u8; w * h];
        let r = p.process(w, h, &m, &mut out).unwrap();
        let mut want = vec![0u8; w * h];
        for y in 2..10 {
            for x in 2..14 {
                want[y * w + x] = 1;
            }
        }
        assert_eq!(out, want);
        assert_eq!(r.islands.changed_components, 1);
        assert_eq!(r.holes.changed_pixels, 9);
    }
}
