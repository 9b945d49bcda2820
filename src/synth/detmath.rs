//! Elementary functions built only from `+ - * /`, `sqrt`, `floor` and `round`.
//!
//! Why: a synthetic capture must be byte-identical for the same seed on every machine.
//! IEEE 754 makes `+ - * / sqrt` correctly rounded, so they agree everywhere (Rust never fuses
//! them into FMA on its own), but `sin`, `cos`, `exp`, `ln` and `powf` come from the platform's
//! libm, whose last-bit rounding differs between glibc, musl, macOS and MSVC. One differing ulp
//! in a light direction or a tone-curve entry can flip a quantised pixel. These versions are
//! accurate to about 1e-13 relative, far below anything an 8-bit or 16-bit output can show,
//! and give the same bits everywhere. They run only in set-up and table building, never per pixel.

use std::f64::consts::{FRAC_PI_2, LN_2, PI, TAU};

/// `sin(x)`: reduction to [-pi/2, pi/2], then the Taylor series to x^19
/// (truncation error below (pi/2)^21 / 21! ~ 8e-15).
pub fn sin(x: f64) -> f64 {
    if !x.is_finite() {
        return f64::NAN;
    }
    let mut r = x - (x / TAU).round() * TAU;
    if r > FRAC_PI_2 {
        r = PI - r;
    } else if r < -FRAC_PI_2 {
        r = -PI - r;
    }
    let r2 = r * r;
    let mut term = r;
    let mut sum = r;
    for n in 1..10 {
        let k = (2 * n) as f64;
        term *= -r2 / (k * (k + 1.0));
        sum += term;
    }
    sum
}

/// `cos(x) = sin(x + pi/2)`.
pub fn cos(x: f64) -> f64 {
    sin(x + FRAC_PI_2)
}

/// `exp(x)`: x = k ln2 + r with |r| <= ln2/2, the series of e^r to r^17, times 2^k built from
/// the exponent bits (exact).
pub fn exp(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x > 709.0 {
        return f64::INFINITY;
    }
    if x < -708.0 {
        return 0.0;
    }
    let k = (x / LN_2).round();
    let r = x - k * LN_2;
    let mut term = 1.0;
    let mut sum = 1.0;
    for n in 1..18 {
        term *= r / n as f64;
        sum += term;
    }
    sum * f64::from_bits(((k as i64 + 1023) as u64) << 52)
}

/// Natural logarithm for positive normal numbers (0 and negatives give -inf / NaN):
/// x = m 2^e with m in [sqrt(1/2), sqrt(2)), ln m = 2 atanh((m-1)/(m+1)) by its series.
pub fn ln(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::NEG_INFINITY;
    }
    if x.is_infinite() {
        return f64::INFINITY;
    }
    // Scale subnormals into the normal range first.
    let (x, extra) = if x < f64::MIN_POSITIVE { (x * 18_014_398_509_481_984.0, -54) } else { (x, 0) };
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023 + extra;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | (1023u64 << 52));
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut term = s;
    let mut sum = s;
    for n in 1..14 {
        term *= s2;
        sum += term / (2 * n + 1) as f64;
    }
    2.0 * sum + e as f64 * LN_2
}

/// `x^y` for x >= 0.
pub fn pow(x: f64, y: f64) -> f64 {
    if x == 0.0 {
        return if y > 0.0 { 0.0 } else { f64::INFINITY };
    }
    exp(y * ln(x))
}

/// Degrees to radians.
pub fn rad(deg: f64) -> f64 {
    deg * (PI / 180.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // The platform libm is the reference; the tolerances are far below what any 8/16-bit
        // output of the generator can resolve.
        #[test]
        fn sin_cos_match_libm(x in -50.0f64..50.0) {
            prop_assert!((sin(x) - x.sin()).abs() < 1e-12);
            prop_assert!((cos(x) - x.cos()).abs() < 1e-12);
        }

        #[test]
        fn exp_ln_pow_match_libm(x in 1e-6f64..1e3, y in -3.0f64..3.0) {
            prop_assert!((ln(x) - x.ln()).abs() < 1e-12 * (1.0 + x.ln().abs()));
            prop_assert!((exp(y) - y.exp()).abs() < 1e-13 * y.exp());
            let p = x.powf(y);
            prop_assert!((pow(x, y) - p).abs() <= 1e-11 * p);
        }
    }

    #[test]
    fn edge_cases() {
        assert_eq!(pow(0.0, 2.0), 0.0);
        assert_eq!(exp(-1000.0), 0.0);
        assert!(ln(-1.0).is_nan());
        assert_eq!(ln(1.0), 0.0);
        assert!((ln(1e-310) - 1e-310f64.ln()).abs() < 1e-9);
    }
}
