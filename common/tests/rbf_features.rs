//! The RBF features behind every `rbf-q` basis policy: the kernel grid finds exactly
//! the kernels within the cutoff (against a scan of all of them, with the heading
//! wrapped), with exp_fast's values.

use metapolicy_common::math::{PI, exp_fast};
use metapolicy_common::policies::rbf_q::RbfFeatures;
use metapolicy_common::seed;

const LOW: [f64; 4] = [-3.5, -2.0, -0.3, -PI];
const HIGH: [f64; 4] = [3.5, 2.0, 0.3, PI];
const ANGULAR: [bool; 4] = [false, false, false, true];
const WIDTHS: [f64; 4] = [0.42, 0.4, 0.15, 0.2 * PI];
const CUTOFF: f64 = 2.5;

fn centres(rng: &mut seed::SimRng) -> Vec<Vec<f64>> {
    (0..2000)
        .map(|_| {
            (0..4)
                .map(|j| seed::uniform(rng, LOW[j], HIGH[j]))
                .collect()
        })
        .collect()
}

/// States in and a little beyond the box, a fifth of them at the heading's wrap.
fn states(rng: &mut seed::SimRng) -> Vec<[f64; 4]> {
    (0..3000)
        .map(|i| {
            let mut s = [0.0; 4];
            for j in 0..4 {
                s[j] = seed::uniform(rng, 1.2 * LOW[j], 1.2 * HIGH[j]);
            }
            if i % 5 == 0 {
                s[3] = if i % 2 == 0 { PI - 0.01 } else { -PI + 0.01 };
            }
            s
        })
        .collect()
}

/// Every kernel within the cutoff, by scanning all of them the way the grid measures.
fn scan(centres: &[Vec<f64>], s: &[f64; 4]) -> Vec<(u32, u64)> {
    let mut found: Vec<(u32, u64)> = centres
        .iter()
        .enumerate()
        .filter_map(|(k, c)| {
            let mut r = 0.0;
            for j in 0..4 {
                let z = s[j] * (1.0 / WIDTHS[j]) - c[j] / WIDTHS[j];
                let z = if ANGULAR[j] {
                    let period = 2.0 * PI / WIDTHS[j];
                    if z > 0.5 * period {
                        z - period
                    } else if z < -0.5 * period {
                        z + period
                    } else {
                        z
                    }
                } else {
                    z
                };
                r += z * z;
            }
            (r <= CUTOFF * CUTOFF).then(|| (k as u32, exp_fast(-0.5 * r).to_bits()))
        })
        .collect();
    found.sort_unstable();
    found
}

fn bits(features: &[(u32, f64)]) -> Vec<(u32, u64)> {
    features.iter().map(|&(k, v)| (k, v.to_bits())).collect()
}

#[test]
fn the_grid_finds_exactly_the_kernels_within_the_cutoff() {
    let mut rng = seed::rng(8);
    let centres = centres(&mut rng);
    let features = RbfFeatures::new(&centres, &WIDTHS, &ANGULAR, false, CUTOFF);
    let mut out = Vec::new();
    let mut total = 0;
    for s in states(&mut rng) {
        features.active(&s, &mut out);
        let mut got = bits(&out);
        got.sort_unstable();
        assert_eq!(got, scan(&centres, &s), "state {s:?}");
        total += got.len();
    }
    assert!(
        total > 3000 * 10,
        "too few active kernels to test anything: {total}"
    );
}

#[test]
fn every_vector_level_gives_the_same_features_in_the_same_order() {
    use metapolicy_common::networks::kernels::{Level, available_levels};
    use metapolicy_common::policies::rbf_q::active_features_with;
    let mut rng = seed::rng(9);
    let centres = centres(&mut rng);
    let states = states(&mut rng);
    // A cutoff past exp_lanes's range takes the one-at-a-time exponential.
    for (normalized, cutoff) in [(true, CUTOFF), (false, CUTOFF), (true, 40.0)] {
        let features = RbfFeatures::new(&centres, &WIDTHS, &ANGULAR, normalized, cutoff);
        let (mut portable, mut other) = (Vec::new(), Vec::new());
        let mut total = 0;
        for s in states.iter().step_by(7) {
            active_features_with(Level::Portable, &features, s, &mut portable);
            total += portable.len();
            for level in available_levels() {
                active_features_with(level, &features, s, &mut other);
                assert_eq!(bits(&other), bits(&portable), "{level:?} at {s:?}");
            }
        }
        assert!(total > 400 * 10, "too few active kernels: {total}");
    }
}
