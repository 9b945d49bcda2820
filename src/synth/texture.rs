//! Surface colour (albedo, linear RGB in 0..1) of bricks and mortar.
//!
//! What it imitates, from close-up photos of walls (the unlabelled set in
//! `../shared/real-photos/`, Dais et al. 2021): each brick has one fired colour that differs
//! from its neighbours by a few percent in brightness and hue, with a firing gradient along its
//! length, soft mottling at the centimetre scale, sand-faced grain at the sub-millimetre
//! scale, dark and light speckles (iron spots, sand grains) and pores. Mortar is grey/beige and
//! low in saturation, with visible sand grains, and darker and browner where dirty. Across the
//! wall: stains (rain and dirt runs), efflorescence (white salt bloom, strongest near joints)
//! and soot (dark deposits). Chipped brick shows fresher, lighter clay.
//!
//! Palette values are sRGB triples picked from such photos and from brick makers' colour
//! names (red, orange, brown, buff/yellow, grey, dark-fired "blue" bricks); they are decoded
//! to linear light once, with the exact sRGB curve (IEC 61966-2-1).

use super::detmath::pow;
use super::noise::{byte, derive, fbm2, mix, smoothstep, spots, value2};
use super::wall::{E_OUT_EXACT_MM, Surf};
use super::{Palette, Scenario};

/// Red brick faces (sRGB).
const RED: &[[u8; 3]] = &[
    [168, 74, 52],
    [152, 63, 46],
    [180, 90, 64],
    [140, 58, 45],
    [173, 82, 58],
    [158, 70, 60],
    [190, 98, 70],
];
/// Orange / light red.
const ORANGE: &[[u8; 3]] = &[[198, 118, 78], [207, 131, 88], [188, 104, 70], [214, 142, 100], [196, 110, 80]];
/// Brown and purple-brown (weathered engineering bricks).
const BROWN: &[[u8; 3]] = &[[122, 74, 60], [108, 66, 58], [134, 84, 66], [114, 78, 74], [98, 62, 54]];
/// A multi-coloured (reclaimed / blended) wall: reds, yellow (London stock), grey, dark-fired.
const MULTI: &[[u8; 3]] = &[
    [168, 74, 52],
    [150, 66, 50],
    [186, 100, 68],
    [206, 172, 112],
    [190, 158, 104],
    [214, 182, 128],
    [138, 132, 126],
    [118, 116, 114],
    [74, 50, 44],
    [62, 46, 44],
    [122, 74, 60],
    [198, 120, 80],
];

/// Purple-brown and plum (Staffordshire-like), some greyish: beside grey mortar these differ
/// from it more in lightness than in hue.
const PURPLE: &[[u8; 3]] =
    &[[104, 72, 78], [92, 64, 70], [116, 84, 88], [86, 62, 64], [118, 96, 100], [100, 82, 90]];
/// Dark-fired ("blue") bricks.
const DARK_FIRED: &[[u8; 3]] = &[[58, 52, 54], [48, 44, 48], [66, 58, 56], [54, 50, 58], [74, 62, 58]];
/// Buff and yellow stock.
const YELLOW: &[[u8; 3]] =
    &[[206, 172, 112], [196, 160, 104], [214, 182, 128], [188, 150, 98], [220, 192, 142]];
/// Tan and light brown.
const TAN: &[[u8; 3]] = &[[176, 140, 104], [164, 128, 96], [186, 152, 114], [170, 136, 106], [156, 122, 92]];
/// Grey-fired and concrete bricks.
const GREY: &[[u8; 3]] =
    &[[138, 132, 126], [124, 120, 116], [148, 144, 138], [116, 114, 112], [132, 130, 128]];
/// Off-white masonry paint (bricks and joints alike; the bricks' spread is the paint's
/// weathering).
const PAINTED: &[[u8; 3]] = &[[222, 220, 214], [214, 212, 206], [228, 226, 222], [218, 216, 212]];

/// sRGB to linear light (IEC 61966-2-1).
pub fn srgb_to_linear(c: u8) -> f32 {
    let v = c as f64 / 255.0;
    (if v <= 0.04045 { v / 12.92 } else { pow((v + 0.055) / 1.055, 2.4) }) as f32
}

fn lin3(c: [u8; 3]) -> [f32; 3] {
    [srgb_to_linear(c[0]), srgb_to_linear(c[1]), srgb_to_linear(c[2])]
}

/// Colour model of one scenario and seed.
#[derive(Debug, Clone)]
pub struct Texture {
    palette: Vec<[f32; 3]>,
    mortar: [f32; 3],
    dirt: f32,
    stains: f32,
    efflorescence: f32,
    soot: f32,
    s_mottle: u64,
    s_grain: u64,
    s_speck: u64,
    s_pore: u64,
    s_stain: u64,
    s_efflo: u64,
    s_soot: u64,
    s_sand: u64,
    s_dirt: u64,
    /// Must equal the void seed of `Wall` (derive(seed, "pits") ^ 9).
    s_void: u64,
}

#[inline]
fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

#[inline]
fn scale3(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

impl Texture {
    pub fn new(sc: &Scenario, seed: u64) -> Texture {
        let pal: &[[u8; 3]] = match sc.palette {
            Palette::Red => RED,
            Palette::Orange => ORANGE,
            Palette::Brown => BROWN,
            Palette::Multicolor => MULTI,
            Palette::Purple => PURPLE,
            Palette::DarkFired => DARK_FIRED,
            Palette::Yellow => YELLOW,
            Palette::Tan => TAN,
            Palette::Grey => GREY,
            Palette::Painted => PAINTED,
        };
        Texture {
            palette: pal.iter().map(|&c| lin3(c)).collect(),
            mortar: lin3(sc.mortar_srgb),
            dirt: sc.mortar_dirt as f32,
            stains: sc.stains as f32,
            efflorescence: sc.efflorescence as f32,
            soot: sc.soot as f32,
            s_mottle: derive(seed, "mottle"),
            s_grain: derive(seed, "grain"),
            s_speck: derive(seed, "speckle"),
            s_pore: derive(seed, "pore"),
            s_stain: derive(seed, "stain"),
            s_efflo: derive(seed, "efflorescence"),
            s_soot: derive(seed, "soot"),
            s_sand: derive(seed, "mortar-sand"),
            s_dirt: derive(seed, "mortar-dirt"),
            s_void: derive(seed, "pits") ^ 9,
        }
    }

    /// Base (fired) colour of a brick, before texture.
    pub fn brick_base(&self, key: u64) -> [f32; 3] {
        let k = ((key >> 8) % self.palette.len() as u64) as usize;
        let h = mix(key ^ 0x1234_5678);
        let c = self.palette[k];
        // Brightness +-18 %, red/blue balance +-6 %: neighbouring bricks of one batch differ
        // about this much in the photos.
        let bright = 0.82 + 0.36 * byte(h, 0) as f32;
        let warm = 0.06 * (2.0 * byte(h, 1) as f32 - 1.0);
        [c[0] * bright * (1.0 + warm), c[1] * bright, c[2] * bright * (1.0 - warm)]
    }

    /// Luminance-like darkness of the surface seen by the IR imagers: used for the depth holes
    /// on dark spots. Cheap: base colour, soot and dirt only.
    pub fn ir_reflectance(&self, x: f64, y: f64, s: &Surf) -> f32 {
        let base = if s.is_brick { self.brick_base(s.brick.key) } else { self.mortar };
        // Fired clay and mortar stay far brighter in near-IR than in the visible; dark-fired
        // bricks and soot stay dark. The 0.5 + 0.5 mix keeps that ordering.
        let lum = 0.3 * base[0] + 0.59 * base[1] + 0.11 * base[2];
        let soot = self.soot_amount(x, y);
        (0.5 * lum + 0.5 * lum.sqrt() * 0.5) * (1.0 - 0.85 * soot)
    }

    fn soot_amount(&self, x: f64, y: f64) -> f32 {
        if self.soot <= 0.0 {
            return 0.0;
        }
        let f = fbm2(self.s_soot, x * (1.0 / 160.0), y * (1.0 / 90.0), 2);
        self.soot * smoothstep(0.45, 0.75, f) as f32
    }

    /// Albedo (linear RGB) of the surface point (x, y).
    pub fn albedo(&self, x: f64, y: f64, s: &Surf) -> [f32; 3] {
        let mut c = if s.is_brick { self.brick_albedo(x, y, s) } else { self.mortar_albedo(x, y, s) };
        // Wall-scale stains: dirt patches plus vertical rain runs.
        if self.stains > 0.0 {
            let f = fbm2(self.s_stain, x * (1.0 / 80.0), y * (1.0 / 160.0), 2);
            let run = value2(self.s_stain ^ 1, x * (1.0 / 9.0), y * (1.0 / 260.0));
            let a = self.stains * (0.7 * smoothstep(0.5, 0.85, f) + 0.5 * smoothstep(0.65, 0.95, run)) as f32;
            c = lerp3(c, [c[0] * 0.6, c[1] * 0.6, c[2] * 0.56], a.min(1.0));
        }
        if self.efflorescence > 0.0 {
            // Salt bloom: patchy and grainy, concentrated on mortar and the brick margins.
            let near_joint = if s.is_brick { (1.0 - s.d_in / 8.0).clamp(0.0, 1.0) } else { 1.0 };
            // A crust, not a haze: a sharp-edged patch mask times a crisp grain.
            let f = fbm2(self.s_efflo, x * (1.0 / 26.0), y * (1.0 / 18.0), 2);
            let grain = value2(self.s_efflo ^ 3, x * (1.0 / 0.6), y * (1.0 / 0.6));
            let a = self.efflorescence
                * smoothstep(0.6, 0.66, f) as f32
                * (0.05 + 0.95 * near_joint * near_joint) as f32
                * smoothstep(0.25, 0.65, grain) as f32;
            c = lerp3(c, [0.62, 0.61, 0.57], a.min(0.9));
        }
        let soot = self.soot_amount(x, y);
        if soot > 0.0 {
            c = lerp3(c, [0.02, 0.019, 0.018], soot * 0.75);
        }
        c
    }

    fn brick_albedo(&self, x: f64, y: f64, s: &Surf) -> [f32; 3] {
        let b = &s.brick;
        let mut c = self.brick_base(b.key);
        let h = mix(b.key ^ 0xabcd_ef01);
        let u = (s.lx / b.hx) as f32;
        // Firing gradient along the brick (one end nearer the kiln fire), +-10 %, and darker
        // "flashed" ends on some bricks.
        let grad = 0.1 * (2.0 * byte(h, 0) as f32 - 1.0) * u;
        let flash = 0.22 * byte(h, 1) as f32 * smoothstep(0.5, 1.0, u.abs() as f64) as f32;
        // Headers are brick ends, which faced the kiln fire: often darker ("flared headers",
        // the classic look of Flemish bond).
        let flare = if b.header { 0.3 * byte(h, 3) as f32 } else { 0.0 };
        // Mottling at 1-3 cm and 5 mm; darker patches go browner.
        let m = fbm2(self.s_mottle, x * (1.0 / 16.0), y * (1.0 / 16.0), 2) as f32 - 0.5;
        let m2 = value2(self.s_mottle ^ 9, x * (1.0 / 4.5), y * (1.0 / 4.5)) as f32 - 0.5;
        let mottle = 0.22 + 0.2 * byte(h, 2) as f32;
        let shade = (1.0 + grad - flash - flare) * (1.0 + mottle * m + 0.12 * m2);
        // Sand-faced grain at 0.4 and 1 mm.
        let g1 = value2(self.s_grain, x * (1.0 / 0.38), y * (1.0 / 0.38)) as f32 - 0.5;
        let g2 = value2(self.s_grain ^ 5, x * (1.0 / 1.1), y * (1.0 / 1.1)) as f32 - 0.5;
        let gs = shade * (1.0 + 0.2 * g1 + 0.14 * g2);
        c = [c[0] * gs * (1.0 + 0.07 * m), c[1] * gs, c[2] * gs * (1.0 - 0.06 * m)];
        // Dark speckles (iron spots, burnt inclusions, 0.2-0.6 mm), light grains (sand, lime)
        // and pores (small dark pits): round spots, not lattice blobs.
        // Two spot grids, one rotated by (0.8, 0.6) and of another pitch, so that no lattice
        // shows through.
        let (rx, ry) = (0.8 * x - 0.6 * y, 0.6 * x + 0.8 * y);
        let dark =
            spots(self.s_speck, x, y, 1.9, 0.3, 0.3).max(spots(self.s_speck ^ 2, rx, ry, 1.3, 0.25, 0.28))
                as f32;
        let light = spots(self.s_speck ^ 1, x, y, 1.1, 0.3, 0.2) as f32;
        let pore = spots(self.s_pore, rx, ry, 0.8, 0.3, 0.2) as f32;
        c = scale3(c, (1.0 - 0.55 * dark + 0.3 * light) * (1.0 - 0.5 * pore));
        // Fresh clay in chips: lighter and more saturated.
        if s.chip > 0.0 {
            let t = (s.chip as f32 * 0.6).min(0.6);
            c = lerp3(c, [c[0] * 1.3, c[1] * 1.15, c[2] * 1.0], t);
        }
        c
    }

    fn mortar_albedo(&self, x: f64, y: f64, s: &Surf) -> [f32; 3] {
        let mut c = self.mortar;
        // Batch-to-batch and trowel variation along the joints (+-7 %).
        let v = value2(self.s_sand ^ 1, x * (1.0 / 30.0), y * (1.0 / 30.0)) as f32 - 0.5;
        // Sand grains: each ~0.5 mm grain a slightly different grey/beige.
        let g = value2(self.s_sand, x * (1.0 / 0.42), y * (1.0 / 0.42)) as f32 - 0.5;
        let g2 = value2(self.s_sand ^ 2, x * (1.0 / 0.9), y * (1.0 / 0.9)) as f32 - 0.5;
        let tint = value2(self.s_sand ^ 3, x * (1.0 / 0.6), y * (1.0 / 0.6)) as f32 - 0.5;
        // Dark grains (flint, slag) and voids.
        let dark = 1.0 - 0.5 * spots(self.s_sand ^ 4, x, y, 0.9, 0.4, 0.3) as f32;
        let gs = (1.0 + 0.14 * v) * (1.0 + 0.3 * g + 0.18 * g2) * dark;
        // Voids (the same spots as the relief in `Wall::fine_relief`) hold shadow and dirt.
        let void = spots(self.s_void, x, y, 3.0, 0.25, 0.3) as f32;
        // Dust and grime settle in the corner where the mortar meets the brick.
        let corner = 1.0 - 0.12 * (1.0 - s.e_out as f32 / E_OUT_EXACT_MM as f32).max(0.0);
        let gs = gs * corner * (1.0 - 0.4 * void);
        c = [c[0] * gs * (1.0 + 0.08 * tint), c[1] * gs, c[2] * gs * (1.0 - 0.1 * tint)];
        if self.dirt > 0.0 {
            // Dirt collects in the joints: brown-grey patches, deeper in the recess.
            let f = fbm2(self.s_dirt, x * (1.0 / 25.0), y * (1.0 / 18.0), 2);
            let depth_w = (s.z / 8.0).clamp(0.0, 1.0) as f32;
            let a = self.dirt * (0.35 + 0.65 * smoothstep(0.35, 0.7, f) as f32) * (0.6 + 0.4 * depth_w);
            c = lerp3(c, [0.055, 0.045, 0.036], a.min(0.9));
        }
        c
    }
}
