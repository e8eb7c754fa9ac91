//! Which of a stack's lights to use: all of them, k spread evenly over the directions, or an
//! explicit list (`--lights all|16|LIST`).

use std::fmt;
use std::str::FromStr;

use rig_diligent::Stack;

use super::error::{Result, SolveError};

/// A choice of lights out of a stack.
///
/// # Format (`--lights`)
/// - `all`: every light.
/// - `N` (a bare number): N lights spread evenly over the directions ([`spread`]).
/// - `LIST`: 1-based light numbers and inclusive ranges separated by commas, e.g.
///   `1,5,9-12`. A list of one light needs a comma or a range (`7,` or `7-7`), since a
///   bare number is a count.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum LightSelection {
    /// Every light of the stack.
    #[default]
    All,
    /// This many lights, spread evenly over the directions.
    Spread(usize),
    /// These lights, 0-based, in the order given.
    List(Vec<usize>),
}

impl FromStr for LightSelection {
    type Err = SolveError;

    fn from_str(s: &str) -> Result<Self> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("all") {
            return Ok(LightSelection::All);
        }
        let bad = |why: &str| SolveError::Lights(format!("{s:?}: {why}"));
        if let Ok(k) = s.parse::<usize>() {
            if k == 0 {
                return Err(bad("at least one light"));
            }
            return Ok(LightSelection::Spread(k));
        }
        let mut out = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let number = |t: &str| -> Result<usize> {
                match t.trim().parse::<usize>() {
                    Ok(n) if n >= 1 => Ok(n - 1),
                    _ => Err(bad(&format!(
                        "{t:?} is not a light number (they start at 1)"
                    ))),
                }
            };
            match part.split_once('-') {
                Some((a, b)) => {
                    let (a, b) = (number(a)?, number(b)?);
                    if a > b {
                        return Err(bad(&format!("range {part:?} runs backwards")));
                    }
                    out.extend(a..=b);
                }
                None => out.push(number(part)?),
            }
        }
        if out.is_empty() {
            return Err(bad("expected all, a count, or a list like 1,5,9-12"));
        }
        Ok(LightSelection::List(out))
    }
}

impl fmt::Display for LightSelection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LightSelection::All => f.write_str("all"),
            LightSelection::Spread(k) => write!(f, "{k}"),
            LightSelection::List(v) => {
                let parts: Vec<String> = v.iter().map(|i| (i + 1).to_string()).collect();
                write!(f, "{},", parts.join(","))
            }
        }
    }
}

impl LightSelection {
    /// The 0-based indices this selection picks out of `lights`.
    pub fn indices(&self, lights: &[[f32; 3]]) -> Result<Vec<usize>> {
        let q = lights.len();
        match self {
            LightSelection::All => Ok((0..q).collect()),
            LightSelection::Spread(k) if *k > q => Err(SolveError::Lights(format!(
                "{k} lights asked for, the stack has {q}"
            ))),
            LightSelection::Spread(k) => Ok(spread(lights, *k)),
            LightSelection::List(v) => {
                let mut seen = vec![false; q];
                for &i in v {
                    if i >= q {
                        return Err(SolveError::Lights(format!(
                            "light {} asked for, the stack has {q}",
                            i + 1
                        )));
                    }
                    if std::mem::replace(&mut seen[i], true) {
                        return Err(SolveError::Lights(format!(
                            "light {} is listed twice",
                            i + 1
                        )));
                    }
                }
                Ok(v.clone())
            }
        }
    }

    /// The sub-stack of `stack` with the selected lights.
    pub fn apply(&self, stack: &Stack) -> Result<Stack> {
        if *self == LightSelection::All {
            return Ok(stack.clone());
        }
        Ok(stack.select(&self.indices(&stack.lights)?))
    }
}

fn angle(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    let dot: f64 = (0..3).map(|c| f64::from(a[c]) * f64::from(b[c])).sum();
    let na: f64 = (0..3).map(|c| f64::from(a[c]).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = (0..3).map(|c| f64::from(b[c]).powi(2)).sum::<f64>().sqrt();
    (dot / (na * nb)).clamp(-1.0, 1.0).acos()
}

/// Picks `k` of `lights` spread evenly over the directions, by farthest-point sampling on
/// the sphere: the first is the light nearest the mean direction, each next one the light
/// farthest (in angle) from all chosen so far; ties go to the lower index, so the choice is
/// deterministic. Returns 0-based indices in ascending order.
///
/// # Panics
/// If `k > lights.len()`.
pub fn spread(lights: &[[f32; 3]], k: usize) -> Vec<usize> {
    let q = lights.len();
    assert!(k <= q, "{k} of {q} lights");
    if k == 0 {
        return Vec::new();
    }
    let mut mean = [0.0f32; 3];
    for l in lights {
        for c in 0..3 {
            mean[c] += l[c];
        }
    }
    if mean.iter().all(|v| v.abs() < 1e-12) {
        mean = lights[0];
    }
    let first = (0..q)
        .min_by(|&a, &b| angle(&lights[a], &mean).total_cmp(&angle(&lights[b], &mean)))
        .expect("q >= k >= 1");
    let mut chosen = vec![first];
    let mut nearest: Vec<f64> = lights.iter().map(|l| angle(l, &lights[first])).collect();
    while chosen.len() < k {
        let mut best = usize::MAX;
        for i in 0..q {
            // Strictly greater keeps the lowest index among ties; chosen ones are at 0.
            if !chosen.contains(&i) && (best == usize::MAX || nearest[i] > nearest[best]) {
                best = i;
            }
        }
        chosen.push(best);
        for i in 0..q {
            nearest[i] = nearest[i].min(angle(&lights[i], &lights[best]));
        }
    }
    chosen.sort_unstable();
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(n: usize, elevation_deg: f32) -> Vec<[f32; 3]> {
        let (s, c) = elevation_deg.to_radians().sin_cos();
        (0..n)
            .map(|i| {
                let a = i as f32 * std::f32::consts::TAU / n as f32;
                [c * a.cos(), c * a.sin(), s]
            })
            .collect()
    }

    #[test]
    fn parses_all_counts_and_lists() {
        assert_eq!(
            "all".parse::<LightSelection>().unwrap(),
            LightSelection::All
        );
        assert_eq!(
            "16".parse::<LightSelection>().unwrap(),
            LightSelection::Spread(16)
        );
        assert_eq!(
            "1,5,9-11".parse::<LightSelection>().unwrap(),
            LightSelection::List(vec![0, 4, 8, 9, 10])
        );
        assert_eq!(
            "7,".parse::<LightSelection>().unwrap(),
            LightSelection::List(vec![6])
        );
        for bad in ["0", "", "0,1", "3-1", "a,b", "1,,x", "-"] {
            assert!(bad.parse::<LightSelection>().is_err(), "{bad:?}");
        }
        let s: LightSelection = "2,4-5".parse().unwrap();
        assert_eq!(s.to_string().parse::<LightSelection>().unwrap(), s);
    }

    #[test]
    fn lists_are_checked_against_the_stack() {
        let lights = ring(8, 45.0);
        let e = "9,".parse::<LightSelection>().unwrap().indices(&lights);
        assert!(e.unwrap_err().to_string().contains("light 9"));
        let e = "2,2".parse::<LightSelection>().unwrap().indices(&lights);
        assert!(e.unwrap_err().to_string().contains("twice"));
        assert!(LightSelection::Spread(9).indices(&lights).is_err());
        assert_eq!(
            LightSelection::Spread(8).indices(&lights).unwrap(),
            (0..8).collect::<Vec<_>>()
        );
    }

    #[test]
    fn spread_takes_every_other_light_of_a_ring() {
        // On a ring of 16, 8 spread lights are every other one, wherever the first is.
        let lights = ring(16, 40.0);
        let s = spread(&lights, 8);
        assert_eq!(s.len(), 8);
        let parity = s[0] % 2;
        assert!(s.iter().all(|i| i % 2 == parity), "{s:?}");
        // Deterministic.
        assert_eq!(spread(&lights, 8), s);
    }

    #[test]
    fn spread_covers_the_directions_better_than_the_first_k() {
        // Two rings: the first 8 lights are all on the low ring.
        let mut lights = ring(8, 20.0);
        lights.extend(ring(8, 70.0));
        lights.push([0.0, 0.0, 1.0]);
        let coverage = |idx: &[usize]| {
            // The largest angle from any light to its nearest chosen light.
            lights
                .iter()
                .map(|l| {
                    idx.iter()
                        .map(|&i| angle(l, &lights[i]))
                        .fold(f64::MAX, f64::min)
                })
                .fold(0.0, f64::max)
        };
        let s = spread(&lights, 8);
        let first: Vec<usize> = (0..8).collect();
        assert!(coverage(&s) < 0.8 * coverage(&first), "{s:?}");
        assert!(
            s.contains(&16),
            "the overhead light starts the spread: {s:?}"
        );
    }
}
