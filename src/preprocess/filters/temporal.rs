//! Temporal filter (librealsense `src/proc/temporal-filter.h/.cpp`).
//!
//! Per pixel it keeps the last output `last[i]` and an 8-bit validity history `history[i]` (one
//! bit per frame slot; slot `k` cycles 0..7, `mask = 1 << k`). For each frame:
//! - `cur != 0`, `last == 0`: `last = cur`, `history = mask`;
//! - `cur != 0`, `last != 0`: if `|cur - last| < delta`: `history |= mask`,
//!   `out = last = T(alpha * cur + (1 - alpha) * last)` (plain truncation for `u16`); else
//!   `last = cur`, `history = mask`;
//! - `cur == 0`: if `last != 0` and the persistence table says the pixel was valid often enough
//!   lately, `out = last`; in every `cur == 0` case `history &= !mask`.
//!
//! Persistence modes (`HOLES_FILL` option, 0..=8): 0 off, 1 valid in 8/8, 2 in 2 of the last 3,
//! 3 in 2 of the last 4, 4 in 2 of 8, 5 in 1 of the last 2, 6 in 1 of the last 5, 7 in 1 of 8,
//! 8 always. The table is built like `recalc_persistence_map`: rule evaluated on the history
//! rotated right by the phase, for all 256 histories and 8 phases. Options: alpha 0..=1
//! (default 0.4), delta 1..=100 (default 20, raw units), persistence 0..=8 (default 3).
//! A fresh filter (or one whose frame size changed) starts with empty history at phase 0, so it
//! returns its first frame unchanged.

use serde::{Deserialize, Serialize};

use super::DepthSample;
use crate::preprocess::{Result, check_len, check_range};

/// Temporal filter parameters, as librealsense's options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemporalParams {
    /// FILTER_SMOOTH_ALPHA, weight of the current frame, 0..=1.
    pub alpha: f32,
    /// FILTER_SMOOTH_DELTA, in raw units of the frame, 1..=100.
    pub delta: u8,
    /// HOLES_FILL persistence mode, 0..=8.
    pub persistence: u8,
}

impl TemporalParams {
    /// librealsense's defaults (temporal-filter.cpp): 0.4, 20, 3.
    pub const LIBREALSENSE_DEFAULT: TemporalParams = TemporalParams { alpha: 0.4, delta: 20, persistence: 3 };
    /// The paper author's settings: 0.7, 10, 2.
    pub const AUTHOR: TemporalParams = TemporalParams { alpha: 0.7, delta: 10, persistence: 2 };

    /// Checks every option against librealsense's range.
    pub fn validate(&self) -> Result<()> {
        check_range("temporal alpha", f64::from(self.alpha), 0.0, 1.0)?;
        check_range("temporal delta", f64::from(self.delta), 1.0, 100.0)?;
        check_range("temporal persistence", f64::from(self.persistence), 0.0, 8.0)
    }
}

/// Builds the 256-entry credibility table: bit `phase` of `table[h]` says whether history `h`,
/// seen at that phase, is credible enough under `persistence`.
pub fn persistence_table(persistence: u8) -> [u8; 256] {
    let rule = |h: u8| -> bool {
        // Bit 7 is the newest frame, bit 0 the oldest (temporal-filter.cpp `recalc_persistence_map`).
        let newest = |n: u32| (h >> (8 - n)).count_ones();
        match persistence {
            1 => h.count_ones() >= 8,
            2 => newest(3) >= 2,
            3 => newest(4) >= 2,
            4 => h.count_ones() >= 2,
            5 => newest(2) >= 1,
            6 => newest(5) >= 1,
            7 => h.count_ones() >= 1,
            8 => true,
            _ => false,
        }
    };
    let mut table = [0u8; 256];
    for phase in 0..8u32 {
        for (i, t) in table.iter_mut().enumerate() {
            let pos = (i as u8).rotate_right(phase);
            if rule(pos) {
                *t |= 1 << phase;
            }
        }
    }
    table
}

/// The temporal filter over frames of `T` (`u16` Z16 or `f32` disparity).
#[derive(Debug, Clone)]
pub struct TemporalFilter<T: DepthSample> {
    params: TemporalParams,
    table: [u8; 256],
    last: Vec<T>,
    history: Vec<u8>,
    phase: u8,
    size: (usize, usize),
}

impl<T: DepthSample> TemporalFilter<T> {
    /// A fresh filter with validated parameters.
    pub fn new(params: TemporalParams) -> Result<Self> {
        params.validate()?;
        Ok(TemporalFilter {
            params,
            table: persistence_table(params.persistence),
            last: Vec::new(),
            history: Vec::new(),
            phase: 0,
            size: (0, 0),
        })
    }

    /// Its parameters.
    pub fn params(&self) -> TemporalParams {
        self.params
    }

    /// Forgets all history, as librealsense does when an option changes.
    pub fn reset(&mut self) {
        self.last.iter_mut().for_each(|v| *v = T::default());
        self.history.iter_mut().for_each(|h| *h = 0);
        self.phase = 0;
    }

    /// Filters one frame in place, updating the history. A frame of a new size starts afresh
    /// (librealsense's `update_configuration` on a new profile).
    pub fn process(&mut self, frame: &mut [T], width: usize, height: usize) -> Result<()> {
        check_len("temporal frame", frame.len(), width, height, 1)?;
        if self.size != (width, height) {
            self.size = (width, height);
            self.last.clear();
            self.last.resize(frame.len(), T::default());
            self.history.clear();
            self.history.resize(frame.len(), 0);
        }
        let mask = 1u8 << self.phase;
        let alpha = self.params.alpha;
        let oma = 1.0f32 - alpha;
        let delta = self.params.delta;
        for ((px, last), hist) in frame.iter_mut().zip(self.last.iter_mut()).zip(self.history.iter_mut()) {
            let cur = *px;
            let prev = *last;
            if cur.is_nonzero() {
                if !prev.is_nonzero() {
                    *last = cur;
                    *hist = mask;
                } else if cur.diff_below(prev, delta) {
                    *hist |= mask;
                    let r = cur.temporal_blend(prev, alpha, oma);
                    *px = r;
                    *last = r;
                } else {
                    *last = cur;
                    *hist = mask;
                }
            } else {
                if prev.is_nonzero() && self.table[usize::from(*hist)] & mask != 0 {
                    *px = prev;
                }
                *hist &= !mask;
            }
        }
        self.phase = (self.phase + 1) % 8;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_matches_direct_rule() {
        // Mode 2 ("2 of the last 3"): at phase p the previous frame is bit p-1, then p-2, p-3.
        let t = persistence_table(2);
        for h in 0..=255u8 {
            for p in 0..8u32 {
                let bit = |k: u32| (h >> ((p + 8 - k) % 8)) & 1;
                let want = bit(1) + bit(2) + bit(3) >= 2;
                assert_eq!(t[usize::from(h)] & (1 << p) != 0, want, "h {h:08b} p {p}");
            }
        }
        assert_eq!(persistence_table(0), [0u8; 256]);
        assert_eq!(persistence_table(8), [255u8; 256]);
    }

    #[test]
    fn first_frame_unchanged_then_persistence_fills() {
        let mut f = TemporalFilter::<u16>::new(TemporalParams::AUTHOR).unwrap();
        let mut a = [100u16, 200, 0];
        f.process(&mut a, 3, 1).unwrap();
        assert_eq!(a, [100, 200, 0]);
        let mut b = [104u16, 200, 0];
        f.process(&mut b, 3, 1).unwrap();
        // 0.7 * 104 + 0.3 * 100 = 102.8 -> 102 (truncated).
        assert_eq!(b, [102, 200, 0]);
        // Valid in frames 0 and 1: 2 of the last 3, so a hole in frame 2 is filled.
        let mut c = [0u16, 0, 0];
        f.process(&mut c, 3, 1).unwrap();
        assert_eq!(c, [102, 200, 0]);
        assert!(f.process(&mut c, 2, 1).is_err());
        assert!(
            TemporalFilter::<f32>::new(TemporalParams { persistence: 9, ..TemporalParams::AUTHOR }).is_err()
        );
    }
}
