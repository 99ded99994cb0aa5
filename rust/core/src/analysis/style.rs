//! Telling dance styles apart from the qualities of movement: a window's feature is the mean
//! and the spread of each quality over it ([`crate::analysis::qualities`], so it reads any skeleton
//! the same way), and a nearest-centroid classifier over features scaled to unit spread
//! names the style (Rocchio's classifier: a few numbers per style, fit in one pass, and as
//! good as anything on styles this far apart; a small well-known model the choreographer can
//! retrain from tagged takes in milliseconds).

use crate::analysis::qualities::Qualities;

/// Numbers in a window's feature: the mean, then the standard deviation, of each quality.
pub const FEATURE: usize = 2 * Qualities::NAMES.len();
/// Seconds of movement a style is read from when nothing else is asked.
pub const DEFAULT_WINDOW: f64 = 4.0;

/// The feature of one window of per-frame qualities.
#[must_use]
pub fn window_feature(frames: &[Qualities]) -> [f64; FEATURE] {
    let n = frames.len().max(1) as f64;
    let mean = Qualities::mean(frames).to_array();
    let mut var = [0.0; Qualities::COUNT];
    for q in frames {
        for (v, (x, m)) in var.iter_mut().zip(q.to_array().iter().zip(&mean)) {
            *v += (x - m) * (x - m) / n;
        }
    }
    let k = Qualities::COUNT;
    std::array::from_fn(|i| if i < k { mean[i] } else { var[i - k].sqrt() })
}

/// The features of a take's windows of `window` seconds every `hop` seconds, at `frame_time`.
#[must_use]
pub fn take_features(
    frames: &[Qualities],
    frame_time: f64,
    window: f64,
    hop: f64,
) -> Vec<[f64; FEATURE]> {
    let n = ((window / frame_time).round() as usize).max(2);
    let h = ((hop / frame_time).round() as usize).max(1);
    if frames.len() < n {
        return Vec::new();
    }
    (0..=frames.len() - n)
        .step_by(h)
        .map(|s| window_feature(&frames[s..s + n]))
        .collect()
}

/// A style recognised, with how sure.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The style's index in [`StyleModel::names`].
    pub style: usize,
    /// `(d2 - d1) / (d2 + d1)` for the nearest and the next centroid: 0 halfway between two
    /// styles, 1 on a centroid (1 too when the model knows one style).
    pub confidence: f64,
}

/// Nearest-centroid styles.
#[derive(Debug, Clone, PartialEq)]
pub struct StyleModel {
    names: Vec<String>,
    centroids: Vec<[f64; FEATURE]>,
    scale: [f64; FEATURE],
}

impl StyleModel {
    /// A model of the styles of labelled windows (`labels[i]` names the style of
    /// `features[i]`); styles in order of first appearance. `None` without a window.
    #[must_use]
    pub fn fit(labels: &[&str], features: &[[f64; FEATURE]]) -> Option<StyleModel> {
        if features.is_empty() || labels.len() != features.len() {
            return None;
        }
        let n = features.len() as f64;
        let mean: [f64; FEATURE] =
            std::array::from_fn(|d| features.iter().map(|f| f[d]).sum::<f64>() / n);
        // Each number scaled by its spread over all windows, so none dominates by its unit.
        let scale: [f64; FEATURE] = std::array::from_fn(|d| {
            let v = features
                .iter()
                .map(|f| (f[d] - mean[d]).powi(2))
                .sum::<f64>()
                / n;
            if v.sqrt() > 1e-12 {
                1.0 / v.sqrt()
            } else {
                1.0
            }
        });
        let mut names: Vec<String> = Vec::new();
        let mut sums: Vec<([f64; FEATURE], f64)> = Vec::new();
        for (label, f) in labels.iter().zip(features) {
            let k = names.iter().position(|n| n == label).unwrap_or_else(|| {
                names.push((*label).to_string());
                sums.push(([0.0; FEATURE], 0.0));
                names.len() - 1
            });
            for (s, (x, c)) in sums[k].0.iter_mut().zip(f.iter().zip(&scale)) {
                *s += x * c;
            }
            sums[k].1 += 1.0;
        }
        let centroids = sums.into_iter().map(|(s, c)| s.map(|v| v / c)).collect();
        Some(StyleModel {
            names,
            centroids,
            scale,
        })
    }

    /// The styles, in the order their indices refer to.
    #[must_use]
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The style nearest `feature`.
    #[must_use]
    pub fn classify(&self, feature: &[f64; FEATURE]) -> Verdict {
        let x: [f64; FEATURE] = std::array::from_fn(|d| feature[d] * self.scale[d]);
        let mut d: Vec<(f64, usize)> = self
            .centroids
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let s: f64 = c.iter().zip(&x).map(|(a, b)| (a - b) * (a - b)).sum();
                (s.sqrt(), k)
            })
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        let confidence = match d.get(1) {
            Some(next) if next.0 + d[0].0 > 0.0 => (next.0 - d[0].0) / (next.0 + d[0].0),
            _ => 1.0,
        };
        Verdict {
            style: d[0].1,
            confidence,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(energy: f64, expansion: f64) -> Qualities {
        Qualities {
            energy,
            expansion,
            level: 0.7,
            symmetry: 0.9,
            tempo: 2.0,
        }
    }

    #[test]
    fn a_window_is_its_mean_and_spread() {
        let f = window_feature(&[q(1.0, 0.2), q(3.0, 0.4)]);
        assert!(
            (f[0] - 2.0).abs() < 1e-12 && (f[5] - 1.0).abs() < 1e-12,
            "{f:?}"
        );
        assert!(
            (f[1] - 0.3).abs() < 1e-12 && (f[6] - 0.1).abs() < 1e-12,
            "{f:?}"
        );
        assert!(f[7].abs() < 1e-12, "a constant level does not spread");
        let frames: Vec<Qualities> = (0..100).map(|i| q(f64::from(i), 0.3)).collect();
        let w = take_features(&frames, 0.1, 4.0, 2.0);
        assert_eq!(w.len(), 4, "windows of 40 frames every 20 in 100");
        assert!((w[1][0] - 39.5).abs() < 1e-12);
    }

    #[test]
    fn the_nearest_centroid_names_the_style() {
        let calm: Vec<[f64; FEATURE]> = (0..5)
            .map(|i| window_feature(&[q(0.1 + 0.01 * f64::from(i), 0.3), q(0.2, 0.3)]))
            .collect();
        let wild: Vec<[f64; FEATURE]> = (0..5)
            .map(|i| window_feature(&[q(2.0 + 0.1 * f64::from(i), 0.5), q(1.0, 0.6)]))
            .collect();
        let labels: Vec<&str> = ["calm"; 5].into_iter().chain(["wild"; 5]).collect();
        let all: Vec<[f64; FEATURE]> = calm.iter().chain(&wild).copied().collect();
        let m = StyleModel::fit(&labels, &all).unwrap();
        assert_eq!(m.names(), ["calm", "wild"]);
        let v = m.classify(&window_feature(&[q(1.8, 0.5), q(1.1, 0.55)]));
        assert_eq!(v.style, 1);
        assert!(v.confidence > 0.2, "{v:?}");
        let halfway: [f64; FEATURE] = std::array::from_fn(|d| {
            0.5 * (calm.iter().map(|f| f[d]).sum::<f64>() + wild.iter().map(|f| f[d]).sum::<f64>())
                / 5.0
        });
        assert!(m.classify(&halfway).confidence < 0.05);
        assert!(StyleModel::fit(&[], &[]).is_none());
    }
}
