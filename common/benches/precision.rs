//! Issue 31's prototype, measured before anything is adopted: the 4000 x 32 x 32
//! product of the networks' kernels (`gemm_acc`) against the same register
//! blocking in f32, and with fused multiply-adds, in f64 and f32. Every variant sums
//! each output over k in order, so each is as deterministic as the kernel it could
//! replace; only the precision or the rounding of a step differs.
//!
//! ```sh
//! cargo bench -p metapolicy-common --bench precision
//! ```
//!
//! The AVX2 variants only (this machine's best level); on a CPU without AVX2 and
//! FMA the bench measures the kernel alone.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metapolicy_common::networks::kernels::{self, Level};
use metapolicy_common::seed;

const ROWS: usize = 4000;
const K: usize = 32;
const WIDTH: usize = 32;
/// Rows in a register block, as the kernel's `gemm_block`.
const R: usize = 4;

/// The kernel's blocking for any float type, compiled for `$features`: R rows x `L`
/// columns of sums in registers while k runs; `fused` adds each product with one
/// rounding.
macro_rules! blocked {
    ($name:ident, $t:ty, $lanes:expr, $fused:expr, $features:literal) => {
        /// # Safety
        /// The CPU must have the target features.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        unsafe fn $name(out: &mut [$t], a: &[$t], kdim: usize, m: &[$t], width: usize) {
            const L: usize = $lanes;
            let rows = out.len() / width;
            for r in (0..rows / R * R).step_by(R) {
                for c in (0..width / L * L).step_by(L) {
                    let mut acc = [[0.0 as $t; L]; R];
                    for (i, row) in acc.iter_mut().enumerate() {
                        row.copy_from_slice(&out[(r + i) * width + c..(r + i) * width + c + L]);
                    }
                    for k in 0..kdim {
                        let v: &[$t; L] = m[k * width + c..k * width + c + L].try_into().unwrap();
                        for (i, row) in acc.iter_mut().enumerate() {
                            let coeff = a[(r + i) * kdim + k];
                            for j in 0..L {
                                row[j] = if $fused {
                                    coeff.mul_add(v[j], row[j])
                                } else {
                                    row[j] + coeff * v[j]
                                };
                            }
                        }
                    }
                    for (i, row) in acc.iter().enumerate() {
                        out[(r + i) * width + c..(r + i) * width + c + L].copy_from_slice(row);
                    }
                }
            }
        }
    };
}

blocked!(f64_unfused, f64, 8, false, "avx2");
blocked!(f64_fused, f64, 8, true, "avx2,fma");
blocked!(f32_unfused, f32, 16, false, "avx2");
blocked!(f32_fused, f32, 16, true, "avx2,fma");

fn random(n: usize, s: u64) -> Vec<f64> {
    let mut rng = seed::rng(s);
    (0..n).map(|_| seed::uniform(&mut rng, -1.0, 1.0)).collect()
}

fn product(c: &mut Criterion) {
    let (a, m, out) = (
        random(ROWS * K, 1),
        random(K * WIDTH, 2),
        random(ROWS * WIDTH, 3),
    );
    let single = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let (a32, m32) = (single(&a), single(&m));
    let mut group = c.benchmark_group("precision");
    group.throughput(Throughput::Elements((2 * ROWS * K * WIDTH) as u64));
    let name = format!("{ROWS}x{K}x{WIDTH}");
    let mut o = out.clone();
    group.bench_function(format!("{name}/f64 kernel (avx2, unfused)"), |b| {
        b.iter(|| kernels::gemm_acc_with(Level::Avx2, &mut o, &a, K, &m, WIDTH))
    });
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // The prototype's f64 unfused must be the kernel's bits, or it measures
        // something else.
        let (mut mine, mut theirs) = (out.clone(), out.clone());
        // SAFETY: AVX2 and FMA were detected just above.
        unsafe { f64_unfused(&mut mine, &a, K, &m, WIDTH) };
        kernels::gemm_acc_with(Level::Avx2, &mut theirs, &a, K, &m, WIDTH);
        assert!(
            mine.iter()
                .zip(&theirs)
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        let mut o = out.clone();
        group.bench_function(format!("{name}/f64 prototype (avx2, unfused)"), |b| {
            b.iter(|| unsafe { f64_unfused(&mut o, &a, K, &m, WIDTH) })
        });
        group.bench_function(format!("{name}/f64 fused (avx2+fma)"), |b| {
            b.iter(|| unsafe { f64_fused(&mut o, &a, K, &m, WIDTH) })
        });
        let mut o32 = single(&out);
        group.bench_function(format!("{name}/f32 (avx2, unfused)"), |b| {
            b.iter(|| unsafe { f32_unfused(&mut o32, &a32, K, &m32, WIDTH) })
        });
        group.bench_function(format!("{name}/f32 fused (avx2+fma)"), |b| {
            b.iter(|| unsafe { f32_fused(&mut o32, &a32, K, &m32, WIDTH) })
        });
    }
    group.finish();
}

criterion_group!(benches, product);
criterion_main!(benches);
