//! Hole-filling filter (librealsense `src/proc/hole-filling-filter.h/.cpp`).
//!
//! Modes (librealsense's HOLES_FILL option of this block, default 1):
//! - `fill_from_left` (0): each row, pixels 1..w-1 in order, an empty pixel takes its left
//!   neighbour's (possibly just filled) value; column 0 is never filled. The paper author's choice.
//! - `farest_from_around` (1): rows 1..h-2, pixels 1..w-1: the largest of up, up-left, left,
//!   down-left, down (up/left may already be filled). In the disparity domain "largest" is the
//!   *nearest* surface; librealsense names it for depth.
//! - `nearest_from_around` (2): the same five, starting from `up` even if it is empty, then any
//!   non-empty neighbour smaller than the current best; so an empty `up` leaves the hole (quirk).
//!
//! "Empty" is `== 0` for Z16 and a zero bit pattern for floats. First and last rows are never
//! touched by modes 1 and 2.

use serde::{Deserialize, Serialize};

use super::DepthSample;
use crate::preprocess::{Result, check_len};

/// The hole-filling method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoleFillMode {
    /// 0: copy the left neighbour.
    FillFromLeft,
    /// 1: largest of the five neighbours (librealsense's spelling).
    FarestFromAround,
    /// 2: smallest non-empty neighbour, seeded from `up`.
    NearestFromAround,
}

impl HoleFillMode {
    /// librealsense's numeric option value.
    pub fn code(self) -> u8 {
        match self {
            HoleFillMode::FillFromLeft => 0,
            HoleFillMode::FarestFromAround => 1,
            HoleFillMode::NearestFromAround => 2,
        }
    }
}

/// The hole-filling filter (stateless).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HoleFillingFilter {
    /// The method.
    pub mode: HoleFillMode,
}

impl HoleFillingFilter {
    /// A filter of the given mode.
    pub fn new(mode: HoleFillMode) -> Self {
        HoleFillingFilter { mode }
    }

    /// Fills holes in place.
    pub fn process<T: DepthSample>(&self, data: &mut [T], width: usize, height: usize) -> Result<()> {
        check_len("hole filling frame", data.len(), width, height, 1)?;
        if width == 0 {
            return Ok(());
        }
        match self.mode {
            HoleFillMode::FillFromLeft => {
                for row in data.chunks_exact_mut(width) {
                    for i in 1..width {
                        if row[i].is_empty_bits() {
                            row[i] = row[i - 1];
                        }
                    }
                }
            }
            HoleFillMode::FarestFromAround | HoleFillMode::NearestFromAround => {
                let farest = self.mode == HoleFillMode::FarestFromAround;
                for j in 1..height.saturating_sub(1) {
                    for i in 1..width {
                        let p = j * width + i;
                        if !data[p].is_empty_bits() {
                            continue;
                        }
                        let mut tmp = data[p - width];
                        for q in [p - width - 1, p - 1, p + width - 1, p + width] {
                            let n = data[q];
                            if farest {
                                if n > tmp {
                                    tmp = n;
                                }
                            } else if !n.is_empty_bits() && n < tmp {
                                tmp = n;
                            }
                        }
                        data[p] = tmp;
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_on_a_small_frame() {
        let base: [u16; 12] = [5, 0, 0, 7, 9, 0, 3, 0, 0, 4, 6, 8];
        let mut a = base;
        HoleFillingFilter::new(HoleFillMode::FillFromLeft).process(&mut a, 4, 3).unwrap();
        assert_eq!(a, [5, 5, 5, 7, 9, 9, 3, 3, 0, 4, 6, 8]);
        let mut b = base;
        HoleFillingFilter::new(HoleFillMode::FarestFromAround).process(&mut b, 4, 3).unwrap();
        // Row 1, x=1: max(up 0, up-left 5, left 9, down-left 0, down 4) = 9; x=3: max(7, 0, 3, 6, 8) = 8.
        assert_eq!(&b[4..8], &[9, 9, 3, 8]);
        let mut c = base;
        HoleFillingFilter::new(HoleFillMode::NearestFromAround).process(&mut c, 4, 3).unwrap();
        // x=1: up is 0, so it stays 0 (quirk); x=3: min(7, 3, 6, 8) over non-empty = 3.
        assert_eq!(&c[4..8], &[9, 0, 3, 3]);
        assert!(HoleFillingFilter::new(HoleFillMode::FillFromLeft).process(&mut c, 5, 3).is_err());
    }
}
