//! The matrix kernels against the plain loops they must equal bit for bit, on every
//! path the CPU runs (portable, AVX2, AVX-512) and every shape the networks use.

use metapolicy_common::networks::kernels::*;
use metapolicy_common::seed;

fn random(n: usize, s: u64) -> Vec<f64> {
    let mut rng = seed::rng(s);
    (0..n).map(|_| seed::uniform(&mut rng, -1.0, 1.0)).collect()
}

/// Every size the networks use (inputs 1-9, hidden 32-256, GRU gates 96, outputs
/// 1-9), and odd ones around the block sizes.
const DIMS: [usize; 15] = [1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 32, 33, 96, 128];
const ROWS: [usize; 9] = [1, 3, 4, 7, 8, 9, 17, 129, 300];

#[test]
fn every_path_gives_the_plain_loops_bits_on_every_shape() {
    let levels = available_levels();
    let mut checked = 0;
    for (s, &rows) in ROWS.iter().enumerate() {
        for &kdim in &DIMS {
            for &width in &DIMS {
                let seed = (s * 10_000 + kdim * 100 + width) as u64;
                let a = random(rows * kdim, seed);
                let m = random(kdim * width, seed + 1);
                let start = random(rows * width, seed + 2);
                let mut plain = start.clone();
                for r in 0..rows {
                    for k in 0..kdim {
                        for j in 0..width {
                            plain[r * width + j] += a[r * kdim + k] * m[k * width + j];
                        }
                    }
                }
                let b = random(rows * width, seed + 3);
                let tn_start = random(kdim * width, seed + 4);
                let mut tn_plain = tn_start.clone();
                for r in 0..rows {
                    for j in 0..kdim {
                        for c in 0..width {
                            tn_plain[j * width + c] += a[r * kdim + j] * b[r * width + c];
                        }
                    }
                }
                for &level in &levels {
                    let mut blocked = start.clone();
                    gemm_acc_with(level, &mut blocked, &a, kdim, &m, width);
                    assert_eq!(blocked, plain, "gemm {level:?} {rows}x{kdim}x{width}");
                    let mut rowwise = start.clone();
                    for r in 0..rows {
                        axpy_rows_with(
                            level,
                            &mut rowwise[r * width..(r + 1) * width],
                            &a[r * kdim..(r + 1) * kdim],
                            &m,
                            width,
                        );
                    }
                    assert_eq!(rowwise, plain, "axpy {level:?} {rows}x{kdim}x{width}");
                    let mut tn = tn_start.clone();
                    gemm_tn_acc_with(level, &mut tn, &a, kdim, &b, width);
                    assert_eq!(tn, tn_plain, "tn {level:?} {rows}x{kdim}x{width}");
                    checked += 1;
                }
            }
        }
    }
    assert!(checked >= ROWS.len() * DIMS.len() * DIMS.len());
}

#[test]
fn tanh_gives_tanh_fasts_bits_on_every_path() {
    let xs: Vec<f64> = random(4099, 5).iter().map(|x| x * 25.0).collect();
    let plain: Vec<u64> = xs
        .iter()
        .map(|&x| metapolicy_common::math::tanh_fast(x).to_bits())
        .collect();
    for level in available_levels() {
        let mut ys = xs.clone();
        tanh_in_place_with(level, &mut ys);
        let bits: Vec<u64> = ys.iter().map(|y| y.to_bits()).collect();
        assert_eq!(bits, plain, "{level:?}");
    }
}

#[test]
fn the_chosen_level_is_one_the_cpu_runs() {
    assert!(available_levels().contains(&level()));
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        assert_eq!(level(), Level::Avx512);
    }
}
