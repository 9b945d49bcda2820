//! Seeded hashing, value noise and fractal (fbm) noise, written out so that every platform gives
//! the same bits (no `HashMap` order, no libm, no thread-order dependence).
//!
//! The integer mixer is the finaliser of SplitMix64 (Steele, Lea & Flood, "Fast splittable
//! pseudorandom number generators", OOPSLA 2014); its constants are that paper's. Lattice
//! coordinates are spread with the 64-bit golden-ratio constant (2^64 / phi) and the second
//! xxHash64 prime before mixing. Value noise is the classic lattice noise: one hashed value per
//! integer lattice point, blended with the smoothstep weight 3t^2 - 2t^3.

/// The SplitMix64 finaliser: a bijective 64-bit mixer with good avalanche.
#[inline]
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// 2^64 / golden ratio.
const K1: u64 = 0x9e37_79b9_7f4a_7c15;
/// xxHash64's PRIME64_2.
const K2: u64 = 0xc2b2_ae3d_27d4_eb4f;
/// xxHash64's PRIME64_3.
const K3: u64 = 0x1656_67b1_9e37_79f9;

/// Hash of a seed and two integers (one SplitMix64 finalisation of the spread coordinates:
/// enough avalanche for lattice noise, and half the cost of mixing twice).
#[inline]
pub fn hash2(seed: u64, a: i64, b: i64) -> u64 {
    mix(seed ^ (a as u64).wrapping_mul(K1) ^ (b as u64).wrapping_mul(K2).rotate_left(31))
}

/// Hash of a seed and three integers.
#[inline]
pub fn hash3(seed: u64, a: i64, b: i64, c: i64) -> u64 {
    mix(seed ^ mix((a as u64).wrapping_mul(K1) ^ (b as u64).wrapping_mul(K2) ^ (c as u64).wrapping_mul(K3)))
}

/// Derives an independent stream seed from a seed and a label.
pub fn derive(seed: u64, label: &str) -> u64 {
    // FNV-1a over the label (its published offset basis and prime), then mixed with the seed.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in label.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    mix(seed.wrapping_add(K1) ^ mix(h))
}

/// The top 53 bits of a hash as a uniform number in [0, 1).
#[inline]
pub fn unit(h: u64) -> f64 {
    // Through i64: the value is < 2^53 either way (exact), and the signed conversion is one
    // instruction on x86-64 where the unsigned one is a branchy sequence.
    ((h >> 11) as i64) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Byte `k` (0..8) of a hash as a uniform number in [0, 1] (steps of 1/255).
#[inline]
pub fn byte(h: u64, k: u32) -> f64 {
    (((h >> (8 * k)) & 0xff) as i64) as f64 * (1.0 / 255.0)
}

/// Byte `k` of a hash as a uniform number in [-1, 1].
#[inline]
pub fn sbyte(h: u64, k: u32) -> f64 {
    byte(h, k) * 2.0 - 1.0
}

/// An approximately standard normal number from one hash: the sum of four 16-bit uniforms
/// (Irwin-Hall, n = 4, variance 4/12), centred and scaled to unit variance. Its tails stop at
/// +-3.46 sigma, which is harmless for sensor noise and keeps outliers bounded.
#[inline]
pub fn gauss(h: u64) -> f64 {
    let s = (h & 0xffff) + ((h >> 16) & 0xffff) + ((h >> 32) & 0xffff) + (h >> 48);
    (s as f64 * (1.0 / 65535.0) - 2.0) * 1.732_050_807_568_877_2
}

/// `floor` as an integer, without a libm call (`f64::floor` is a function call on x86-64
/// builds without SSE4.1). Exact for |x| < 2^63; NaN gives 0.
#[inline]
pub fn floor_i(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// 2-D value noise in [0, 1], one lattice cell per unit of `x` and `y`.
#[inline]
pub fn value2(seed: u64, x: f64, y: f64) -> f64 {
    let xi = floor_i(x);
    let yi = floor_i(y);
    let tx = smooth(x - xi as f64);
    let ty = smooth(y - yi as f64);
    let v00 = unit(hash2(seed, xi, yi));
    let v10 = unit(hash2(seed, xi + 1, yi));
    let v01 = unit(hash2(seed, xi, yi + 1));
    let v11 = unit(hash2(seed, xi + 1, yi + 1));
    let a = v00 + (v10 - v00) * tx;
    let b = v01 + (v11 - v01) * tx;
    a + (b - a) * ty
}

/// [`value2`] with its gradient: (value, d/dx, d/dy), exact (the smoothstep weight has the
/// derivative 6t(1-t)). Used for shading normals of the fine relief without extra samples.
#[inline]
pub fn value2_d(seed: u64, x: f64, y: f64) -> (f64, f64, f64) {
    let xi = floor_i(x);
    let yi = floor_i(y);
    let (fx, fy) = (x - xi as f64, y - yi as f64);
    let (tx, ty) = (smooth(fx), smooth(fy));
    let (dtx, dty) = (6.0 * fx * (1.0 - fx), 6.0 * fy * (1.0 - fy));
    let v00 = unit(hash2(seed, xi, yi));
    let v10 = unit(hash2(seed, xi + 1, yi));
    let v01 = unit(hash2(seed, xi, yi + 1));
    let v11 = unit(hash2(seed, xi + 1, yi + 1));
    let a = v00 + (v10 - v00) * tx;
    let b = v01 + (v11 - v01) * tx;
    let dx = ((v10 - v00) * (1.0 - ty) + (v11 - v01) * ty) * dtx;
    (a + (b - a) * ty, dx, (b - a) * dty)
}

/// 1-D value noise in [0, 1].
pub fn value1(seed: u64, t: f64) -> f64 {
    let ti = floor_i(t);
    let w = smooth(t - ti as f64);
    let a = unit(hash2(seed, ti, 0));
    let b = unit(hash2(seed, ti + 1, 0));
    a + (b - a) * w
}

/// Fractal value noise: `octaves` octaves with gain 1/2 and lacunarity 2, each octave rotated by
/// the exact rotation (0.8, 0.6) (about 36.87 degrees) and re-seeded so that lattice axes do not
/// line up between octaves. Normalised to [0, 1]; the mean is 0.5.
#[inline]
pub fn fbm2(seed: u64, x: f64, y: f64, octaves: u32) -> f64 {
    let (mut x, mut y) = (x, y);
    let mut amp = 1.0;
    let mut sum = 0.0;
    let mut norm = 0.0;
    for o in 0..octaves {
        sum += amp * value2(seed.wrapping_add(o as u64 * K3), x, y);
        norm += amp;
        amp *= 0.5;
        let (nx, ny) = (0.8 * x - 0.6 * y, 0.6 * x + 0.8 * y);
        x = 2.0 * nx + 17.31;
        y = 2.0 * ny - 9.77;
    }
    sum / norm
}

/// Round spots: the plane is cut into square cells of side `cell`; a cell holds one disc with
/// probability `prob`, of radius `r_frac` x cell scaled by 0.4..1, centred at a random point
/// at least that radius from the cell border (so only the own cell needs checking: one hash).
/// Returns the disc coverage at (x, y), 0..1, with a soft rim of 40 % of the radius.
#[inline]
pub fn spots(seed: u64, x: f64, y: f64, cell: f64, prob: f64, r_frac: f64) -> f64 {
    let (gx, gy) = (x / cell, y / cell);
    let (cx, cy) = (floor_i(gx), floor_i(gy));
    let h = hash2(seed, cx, cy);
    if byte(h, 0) >= prob {
        return 0.0;
    }
    let r = r_frac.min(0.45) * (0.4 + 0.6 * byte(h, 1));
    let px = cx as f64 + r + (1.0 - 2.0 * r) * byte(h, 2);
    let py = cy as f64 + r + (1.0 - 2.0 * r) * byte(h, 3);
    let d = ((gx - px) * (gx - px) + (gy - py) * (gy - py)).sqrt();
    smoothstep(r, 0.6 * r, d)
}

/// [`spots`] with its gradient: (coverage, d/dx, d/dy).
#[inline]
pub fn spots_d(seed: u64, x: f64, y: f64, cell: f64, prob: f64, r_frac: f64) -> (f64, f64, f64) {
    let (gx, gy) = (x / cell, y / cell);
    let (cx, cy) = (floor_i(gx), floor_i(gy));
    let h = hash2(seed, cx, cy);
    if byte(h, 0) >= prob {
        return (0.0, 0.0, 0.0);
    }
    let r = r_frac.min(0.45) * (0.4 + 0.6 * byte(h, 1));
    let px = cx as f64 + r + (1.0 - 2.0 * r) * byte(h, 2);
    let py = cy as f64 + r + (1.0 - 2.0 * r) * byte(h, 3);
    let (dx, dy) = (gx - px, gy - py);
    let d = (dx * dx + dy * dy).sqrt();
    let v = smoothstep(r, 0.6 * r, d);
    // d/dd of smoothstep(r, 0.6 r, d) = 6 t (1 - t) / (0.6 r - r), t = (d - r) / (0.6 r - r).
    let t = ((d - r) / (-0.4 * r)).clamp(0.0, 1.0);
    if t <= 0.0 || t >= 1.0 || d <= 0.0 {
        return (v, 0.0, 0.0);
    }
    let dv_dd = 6.0 * t * (1.0 - t) / (-0.4 * r);
    (v, dv_dd * dx / d / cell, dv_dd * dy / d / cell)
}

/// `smoothstep(e0, e1, x)`: 0 below e0, 1 above e1, Hermite in between.
#[inline]
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    smooth(((x - e0) / (e1 - e0)).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_continuous_and_bounded() {
        let mut prev = value2(7, 0.0, 0.3);
        for i in 1..2000 {
            let v = value2(7, i as f64 * 0.001, 0.3);
            assert!((0.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.01, "jump at step {i}");
            prev = v;
        }
        let f = fbm2(3, 12.5, -4.25, 4);
        assert!((0.0..=1.0).contains(&f));
    }

    proptest::proptest! {
        #[test]
        fn value2_d_matches_value2_and_its_differences(x in -50.0f64..50.0, y in -50.0f64..50.0) {
            let (v, dx, dy) = value2_d(9, x, y);
            proptest::prop_assert_eq!(v.to_bits(), value2(9, x, y).to_bits());
            let h = 1e-6;
            let fdx = (value2(9, x + h, y) - value2(9, x - h, y)) / (2.0 * h);
            let fdy = (value2(9, x, y + h) - value2(9, x, y - h)) / (2.0 * h);
            // Central differences straddling a lattice line see a kink-free join (the
            // derivative is 0 there on both sides), so the tolerance can be tight.
            proptest::prop_assert!((dx - fdx).abs() < 1e-4 && (dy - fdy).abs() < 1e-4,
                "{} {} vs {} {}", dx, dy, fdx, fdy);
        }
    }

    proptest::proptest! {
        #[test]
        fn spots_d_matches_spots_and_its_differences(x in -20.0f64..20.0, y in -20.0f64..20.0) {
            let (v, dx, dy) = spots_d(4, x, y, 3.0, 0.6, 0.3);
            proptest::prop_assert_eq!(v.to_bits(), spots(4, x, y, 3.0, 0.6, 0.3).to_bits());
            let h = 1e-6;
            let fdx = (spots(4, x + h, y, 3.0, 0.6, 0.3) - spots(4, x - h, y, 3.0, 0.6, 0.3)) / (2.0 * h);
            let fdy = (spots(4, x, y + h, 3.0, 0.6, 0.3) - spots(4, x, y - h, 3.0, 0.6, 0.3)) / (2.0 * h);
            proptest::prop_assert!((dx - fdx).abs() < 1e-3 && (dy - fdy).abs() < 1e-3,
                "{} {} vs {} {}", dx, dy, fdx, fdy);
        }
    }

    #[test]
    fn floor_i_matches_floor() {
        for x in [-2.5, -2.0, -1e-300, -0.0, 0.0, 0.3, 1.0, 7.999_999, -7.999_999, 1e15 + 0.5, -1e15 - 0.5] {
            assert_eq!(floor_i(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn gauss_has_unit_variance() {
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for i in 0..n {
            let g = gauss(hash2(11, i, 0));
            s += g;
            s2 += g * g;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "variance {var}");
    }

    #[test]
    fn hashes_differ_by_seed_and_label() {
        assert_ne!(hash2(1, 2, 3), hash2(2, 2, 3));
        assert_ne!(hash2(1, 2, 3), hash2(1, 3, 2));
        assert_ne!(derive(1, "depth"), derive(1, "colour"));
        // Known value: pins the hash so a silent change (which would change every capture) fails.
        assert_eq!(mix(0), 0);
        assert_eq!(mix(1), 0x5692_161d_100b_05e5);
    }
}
