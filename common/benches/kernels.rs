//! The matrix kernels on the shapes of a TRPO update of the paper's MLP (4 -> 32 ->
//! 32 -> 2 over 4,000 steps), at every level the CPU runs, in floating-point
//! operations per second (a multiply and an add count as 2); and tanh per element.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metapolicy_common::networks::kernels::{self, Level};
use metapolicy_common::seed;

fn random(n: usize, s: u64) -> Vec<f64> {
    let mut rng = seed::rng(s);
    (0..n).map(|_| seed::uniform(&mut rng, -1.0, 1.0)).collect()
}

const ROWS: usize = 4000;

fn name(level: Level) -> &'static str {
    match level {
        Level::Portable => "portable",
        Level::Avx2 => "avx2",
        Level::Avx512 => "avx512",
    }
}

fn gemm(c: &mut Criterion) {
    let mut group = c.benchmark_group("gemm_acc");
    for (kdim, width) in [(32, 32), (32, 2), (32, 9), (4, 32), (2, 32)] {
        let a = random(ROWS * kdim, 1);
        let m = random(kdim * width, 2);
        let mut out = random(ROWS * width, 3);
        group.throughput(Throughput::Elements((2 * ROWS * kdim * width) as u64));
        for level in kernels::available_levels() {
            group.bench_function(format!("{ROWS}x{kdim}x{width}/{}", name(level)), |b| {
                b.iter(|| kernels::gemm_acc_with(level, &mut out, &a, kdim, &m, width))
            });
        }
    }
    group.finish();
}

fn gemm_tn(c: &mut Criterion) {
    let mut group = c.benchmark_group("gemm_tn_acc");
    for (adim, bdim) in [(32, 32), (2, 32), (32, 4)] {
        let a = random(ROWS * adim, 1);
        let b = random(ROWS * bdim, 2);
        let mut out = random(adim * bdim, 3);
        group.throughput(Throughput::Elements((2 * ROWS * adim * bdim) as u64));
        for level in kernels::available_levels() {
            group.bench_function(format!("{ROWS}x{adim}x{bdim}/{}", name(level)), |bench| {
                bench.iter(|| kernels::gemm_tn_acc_with(level, &mut out, &a, adim, &b, bdim))
            });
        }
    }
    group.finish();
}

fn tanh(c: &mut Criterion) {
    let mut group = c.benchmark_group("tanh");
    let xs: Vec<f64> = random(ROWS * 32, 4).iter().map(|x| 3.0 * x).collect();
    group.throughput(Throughput::Elements(xs.len() as u64));
    group.bench_function("tanh_fast, one at a time", |b| {
        b.iter(|| {
            let mut ys = xs.clone();
            ys.iter_mut()
                .for_each(|y| *y = metapolicy_common::math::tanh_fast(*y));
            ys
        })
    });
    for level in kernels::available_levels() {
        group.bench_function(format!("tanh_in_place/{}", name(level)), |b| {
            b.iter(|| {
                let mut ys = xs.clone();
                kernels::tanh_in_place_with(level, &mut ys);
                ys
            })
        });
    }
    group.finish();
}

criterion_group!(benches, gemm, gemm_tn, tanh);
criterion_main!(benches);
