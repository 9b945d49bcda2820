//! Frame-relative colour: each RGB channel of a frame re-expressed by that frame's own median and
//! spread, so a classifier sees a pixel's colour *relative to the wall in view* (issue 12, item 2).
//!
//! Why: absolute colour cannot tell purple-brown brick from grey mortar on every wall, and
//! models trained on one set of walls called whole walls of grey or purple bricks mortar. What
//! holds on every wall in view of the robot is relative: the bricks are most of the frame (65-90 %
//! of the pixels), so the frame's median colour is a brick colour, and mortar is what departs
//! from it. Measured with a random forest trained on the CC0 texture crops only and scored on the
//! 24 real photos (a Python check before this was built; the Rust figures are in the README): brick
//! called mortar 9.4 % of pixels on absolute Lab, 0.9 % on per-channel-normalised RGB.
//!
//! The map, per channel `c` with median `m` and median absolute deviation `d` over the frame:
//! `out = clamp(round(NORM_CENTRE + NORM_SCALE * (c - m) / s), 0, 255)` with
//! `s = max(MAD_TO_SIGMA * d, MIN_SPREAD)`: the median goes to 128 and one robust standard
//! deviation to 16 levels, so the output is again an RGB8 image and every feature domain, the
//! lookup tables and the models run on it unchanged.
//!
//! Median and MAD are exact order statistics of the u8 values (the lower median: rank
//! `(n - 1) / 2` of the sorted values). [`FrameNormaliser`] computes them from histograms in two
//! passes over the frame and applies three 256-entry maps; [`normalise_reference`] sorts. A
//! property test (tests/preprocess_props.rs) holds them equal byte for byte.

use super::{PreprocessError, Result};

/// Where a channel's median lands.
pub const NORM_CENTRE: f64 = 128.0;
/// Levels per robust standard deviation.
pub const NORM_SCALE: f64 = 16.0;
/// MAD to standard deviation for a normal distribution.
pub const MAD_TO_SIGMA: f64 = 1.4826;
/// Smallest spread in levels: a flat channel (painted wall, saturated sky) is not blown up into
/// noise.
pub const MIN_SPREAD: f64 = 2.0;

/// A frame's per-channel statistics, in input levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelStats {
    /// R, G, B medians.
    pub median: [u8; 3],
    /// R, G, B median absolute deviations.
    pub mad: [u8; 3],
}

impl ChannelStats {
    /// The spread `s` each channel is divided by.
    pub fn spread(&self) -> [f64; 3] {
        self.mad.map(|d| (MAD_TO_SIGMA * f64::from(d)).max(MIN_SPREAD))
    }

    /// The normalised level of input level `v` in channel `c`.
    pub fn map(&self, c: usize, v: u8) -> u8 {
        let s = self.spread()[c];
        let x = NORM_CENTRE + NORM_SCALE * (f64::from(v) - f64::from(self.median[c])) / s;
        x.round().clamp(0.0, 255.0) as u8
    }
}

/// How a bundle's models see colour.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColourInput {
    /// The frame's RGB as the camera gives it (the paper; every bundle before this).
    #[default]
    Absolute,
    /// [`FrameNormaliser`]'s frame-relative RGB.
    FrameNormalised,
}

impl ColourInput {
    pub const ALL: [ColourInput; 2] = [ColourInput::Absolute, ColourInput::FrameNormalised];

    /// The mode's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ColourInput::Absolute => "absolute",
            ColourInput::FrameNormalised => "frame-normalised",
        }
    }
}

/// The fast normaliser: histograms and three maps, reused across frames (no allocation).
#[derive(Debug, Clone)]
pub struct FrameNormaliser {
    hist: [[u32; 256]; 3],
    maps: [[u8; 256]; 3],
}

impl Default for FrameNormaliser {
    fn default() -> Self {
        FrameNormaliser { hist: [[0; 256]; 3], maps: [[0; 256]; 3] }
    }
}

/// The value at rank `rank` (0-based) of the multiset a 256-bin histogram describes.
fn rank_in(hist: &[u32; 256], rank: u64) -> u8 {
    let mut seen = 0u64;
    for (v, &n) in hist.iter().enumerate() {
        seen += u64::from(n);
        if seen > rank {
            return v as u8;
        }
    }
    255
}

fn check(rgb: &[u8], out: &[u8]) -> Result<usize> {
    if rgb.is_empty() || !rgb.len().is_multiple_of(3) {
        return Err(PreprocessError::Config(format!(
            "frame normalisation: an RGB8 frame of {} bytes is not a whole number of pixels",
            rgb.len()
        )));
    }
    if out.len() != rgb.len() {
        return Err(PreprocessError::Config(format!(
            "frame normalisation: output holds {} bytes, the frame {}",
            out.len(),
            rgb.len()
        )));
    }
    Ok(rgb.len() / 3)
}

impl FrameNormaliser {
    pub fn new() -> Self {
        Self::default()
    }

    /// The statistics of the RGB8 frame `rgb`.
    pub fn stats(&mut self, rgb: &[u8]) -> Result<ChannelStats> {
        let n = check(rgb, rgb)? as u64;
        for h in &mut self.hist {
            h.fill(0);
        }
        for px in rgb.chunks_exact(3) {
            self.hist[0][px[0] as usize] += 1;
            self.hist[1][px[1] as usize] += 1;
            self.hist[2][px[2] as usize] += 1;
        }
        let rank = (n - 1) / 2;
        let mut stats = ChannelStats { median: [0; 3], mad: [0; 3] };
        for c in 0..3 {
            let m = rank_in(&self.hist[c], rank);
            // The deviations' histogram from the values' histogram: |v - m| = k for v = m +- k.
            let mut dev = [0u32; 256];
            for (v, &count) in self.hist[c].iter().enumerate() {
                dev[(v as i32 - i32::from(m)).unsigned_abs() as usize] += count;
            }
            stats.median[c] = m;
            stats.mad[c] = rank_in(&dev, rank);
        }
        Ok(stats)
    }

    /// Writes the frame-relative version of the RGB8 frame `rgb` into `out` (same size) and
    /// returns the statistics it used.
    pub fn normalise(&mut self, rgb: &[u8], out: &mut [u8]) -> Result<ChannelStats> {
        check(rgb, out)?;
        let stats = self.stats(rgb)?;
        self.fill_maps(&stats);
        let [r, g, b] = &self.maps;
        for (o, px) in out.chunks_exact_mut(3).zip(rgb.chunks_exact(3)) {
            o[0] = r[px[0] as usize];
            o[1] = g[px[1] as usize];
            o[2] = b[px[2] as usize];
        }
        Ok(stats)
    }

    /// Normalises `rgb` in place (the statistics are taken before any pixel changes).
    pub fn normalise_in_place(&mut self, rgb: &mut [u8]) -> Result<ChannelStats> {
        let stats = self.stats(rgb)?;
        self.fill_maps(&stats);
        let [r, g, b] = &self.maps;
        for px in rgb.chunks_exact_mut(3) {
            px[0] = r[px[0] as usize];
            px[1] = g[px[1] as usize];
            px[2] = b[px[2] as usize];
        }
        Ok(stats)
    }

    fn fill_maps(&mut self, stats: &ChannelStats) {
        for c in 0..3 {
            for v in 0..256 {
                self.maps[c][v] = stats.map(c, v as u8);
            }
        }
    }
}

/// The plain definition: sort each channel for its median, sort the deviations for the MAD, map
/// every pixel with [`ChannelStats::map`].
pub fn normalise_reference(rgb: &[u8], out: &mut [u8]) -> Result<ChannelStats> {
    let n = check(rgb, out)?;
    let rank = (n - 1) / 2;
    let mut stats = ChannelStats { median: [0; 3], mad: [0; 3] };
    for c in 0..3 {
        let mut v: Vec<u8> = rgb.iter().skip(c).step_by(3).copied().collect();
        v.sort_unstable();
        let m = v[rank];
        let mut d: Vec<u8> = v.iter().map(|&x| x.abs_diff(m)).collect();
        d.sort_unstable();
        stats.median[c] = m;
        stats.mad[c] = d[rank];
    }
    for (o, px) in out.chunks_exact_mut(3).zip(rgb.chunks_exact(3)) {
        for c in 0..3 {
            o[c] = stats.map(c, px[c]);
        }
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_goes_to_128_and_one_spread_to_16_levels() {
        // Red channel: 10 x 100, 10 x 110, 1 x 120 -> median 110, deviations 10 x 10, 10 x 0,
        // 1 x 10 -> MAD 10, spread 14.826.
        let mut rgb = Vec::new();
        for v in [100u8; 10].iter().chain(&[110u8; 10]).chain(&[120u8]) {
            rgb.extend_from_slice(&[*v, 50, 50]);
        }
        let mut out = vec![0u8; rgb.len()];
        let s = FrameNormaliser::new().normalise(&rgb, &mut out).unwrap();
        assert_eq!(s.median, [110, 50, 50]);
        assert_eq!(s.mad, [10, 0, 0]);
        assert_eq!(out[30], 128, "the median pixel");
        assert_eq!(out[60], (128.0f64 + 16.0 * 10.0 / 14.826).round() as u8);
        assert_eq!(out[0], (128.0f64 - 16.0 * 10.0 / 14.826).round() as u8);
        // A flat channel stays at 128 (spread MIN_SPREAD, no deviation).
        assert!(out.chunks_exact(3).all(|p| p[1] == 128 && p[2] == 128));
        let mut r = vec![0u8; rgb.len()];
        assert_eq!(normalise_reference(&rgb, &mut r).unwrap(), s);
        assert_eq!(r, out);
        let mut in_place = rgb.clone();
        assert_eq!(FrameNormaliser::new().normalise_in_place(&mut in_place).unwrap(), s);
        assert_eq!(in_place, out);
    }

    #[test]
    fn a_wall_under_other_light_looks_the_same() {
        // The same scene at two exposures and white balances normalises to nearly the same
        // image: what the models see no longer depends on the light.
        let mut a = Vec::new();
        let mut b = Vec::new();
        for i in 0..400u32 {
            let (r, g, bl) =
                if i % 5 == 0 { (200u32, 190, 170) } else { (150 + i % 7, 70 + i % 5, 50 + i % 3) };
            a.extend_from_slice(&[r as u8, g as u8, bl as u8]);
            b.extend_from_slice(&[(r * 6 / 10) as u8, (g * 7 / 10) as u8, (bl * 9 / 10) as u8]);
        }
        let (mut na, mut nb) = (vec![0u8; a.len()], vec![0u8; b.len()]);
        let mut n = FrameNormaliser::new();
        n.normalise(&a, &mut na).unwrap();
        n.normalise(&b, &mut nb).unwrap();
        // The mortar pixels (every fifth) stand out the same way in both.
        for i in (0..400).step_by(5) {
            for c in 0..3 {
                assert!(
                    na[3 * i + c] > 200 && nb[3 * i + c] > 200,
                    "pixel {i} channel {c}: {} {}",
                    na[3 * i + c],
                    nb[3 * i + c]
                );
            }
        }
    }

    #[test]
    fn bad_buffers_are_errors() {
        let mut n = FrameNormaliser::new();
        assert!(n.normalise(&[], &mut []).is_err());
        assert!(n.normalise(&[1, 2], &mut [0, 0]).is_err());
        assert!(n.normalise(&[1, 2, 3], &mut [0; 6]).is_err());
        assert!(normalise_reference(&[1, 2, 3, 4], &mut [0; 4]).is_err());
    }
}
