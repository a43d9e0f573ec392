//! Procedural textures as vertex colours: a palette and a pattern over the
//! surface parameters `(s, t)` in `[0, 1]` (around and along a lathe body,
//! across a box face).

use rand::Rng;

/// The pattern of a [`Paint`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// One colour.
    Plain,
    /// Bands along `t`.
    Stripes(u32),
    /// A checkerboard of `n x m` cells.
    Checker(u32, u32),
    /// A label: the accent colour between `t0` and `t1`, with a mark at `s` near 0.
    Label(f64, f64),
}

/// A two-colour procedural texture.
#[derive(Debug, Clone, PartialEq)]
pub struct Paint {
    /// Main colour (linear RGB in `[0, 1]`).
    pub base: [f32; 3],
    /// Second colour.
    pub accent: [f32; 3],
    /// Pattern.
    pub pattern: Pattern,
}

fn random_colour(rng: &mut impl Rng) -> [f32; 3] {
    // Hue, saturation, value to RGB, avoiding near-black (invisible on the
    // renderer's black background) and pure white.
    let h = rng.random_range(0.0..6.0f32);
    let s = rng.random_range(0.2..0.9f32);
    let v = rng.random_range(0.35..0.95f32);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

impl Paint {
    /// A single colour.
    pub fn plain(c: [f32; 3]) -> Self {
        Self {
            base: c,
            accent: c,
            pattern: Pattern::Plain,
        }
    }

    /// A random palette and pattern.
    pub fn random(rng: &mut impl Rng) -> Self {
        let base = random_colour(rng);
        let accent = random_colour(rng);
        let pattern = match rng.random_range(0..4) {
            0 => Pattern::Plain,
            1 => Pattern::Stripes(rng.random_range(2..7)),
            2 => Pattern::Checker(rng.random_range(3..9), rng.random_range(2..6)),
            _ => {
                let t0 = rng.random_range(0.2..0.5);
                Pattern::Label(t0, t0 + rng.random_range(0.15..0.4))
            }
        };
        Self {
            base,
            accent,
            pattern,
        }
    }

    /// The colour at surface parameters `(s, t)`.
    pub fn at(&self, s: f64, t: f64) -> [f32; 3] {
        let accent = match self.pattern {
            Pattern::Plain => false,
            Pattern::Stripes(n) => ((t * f64::from(n)).floor() as i64) % 2 == 1,
            Pattern::Checker(n, m) => {
                ((s * f64::from(n)).floor() as i64 + (t * f64::from(m)).floor() as i64) % 2 == 1
            }
            Pattern::Label(t0, t1) => (t0..t1).contains(&t) && !(0.05..0.2).contains(&s),
        };
        if accent { self.accent } else { self.base }
    }

    /// The colour of tile `(i, j)` of a tiled surface (a checkerboard with
    /// a slight per-tile variation).
    pub fn tile(&self, i: usize, j: usize) -> [f32; 3] {
        let c = if (i + j).is_multiple_of(2) {
            self.base
        } else {
            self.accent
        };
        let v = 0.9 + 0.1 * (((i * 7 + j * 13) % 5) as f32 / 4.0);
        c.map(|x| x * v)
    }

    /// The same paint at 45 % brightness (lenses, screens, grips).
    pub fn darker(&self) -> Self {
        Self {
            base: self.base.map(|c| c * 0.45),
            accent: self.accent.map(|c| c * 0.45),
            pattern: self.pattern,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_pick_the_expected_colour() {
        let p = Paint {
            base: [1.0, 0.0, 0.0],
            accent: [0.0, 1.0, 0.0],
            pattern: Pattern::Stripes(4),
        };
        assert_eq!(p.at(0.5, 0.1), [1.0, 0.0, 0.0]);
        assert_eq!(p.at(0.5, 0.3), [0.0, 1.0, 0.0]);
        let c = Paint {
            pattern: Pattern::Checker(2, 2),
            ..p.clone()
        };
        assert_eq!(c.at(0.7, 0.2), [0.0, 1.0, 0.0]);
        assert_eq!(c.at(0.7, 0.7), [1.0, 0.0, 0.0]);
        assert_eq!(p.darker().base, [0.45, 0.0, 0.0]);
    }

    #[test]
    fn random_colours_are_visible() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let c = random_colour(&mut rng);
            let max = c.iter().copied().fold(0.0f32, f32::max);
            assert!((0.34..=0.951).contains(&max), "{c:?}");
        }
    }
}
