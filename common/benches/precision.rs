//! Issue 31's prototype, measured before anything is adopted: the 4000 x 32 x 32
//! product of the networks' kernels (`gemm_acc`) against the same register
//! blocking in f32, and with fused multiply-adds, in f64 and f32. Every variant sums
//! each output over k in order, so each is as deterministic as the kernel it could
//! replace; only the precision or the rounding of a step differs.
//!
//! Then the update's inner step: one Fisher-vector product (a JVP, the categorical
//! Fisher, a VJP; 10 of them are a TRPO update's conjugate gradient) of the
//! meta-policy MLP (4 -> 32 -> 32 -> 2) on 4000 rows, three ways: the networks' own
//! f64 code; a prototype written once for any float type, in f64 (checked to give
//! the networks' bits, so it is the same computation); and that prototype in f32.
//!
//! ```sh
//! cargo bench -p metapolicy-common --bench precision
//! ```
//!
//! The AVX2 variants only (this machine's best level); on a CPU without AVX2 and
//! FMA the bench measures the kernel alone.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use metapolicy_common::networks::dense::Dense;
use metapolicy_common::networks::kernels::{self, Level};
use metapolicy_common::{math, seed};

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

/// The Fisher-vector product for any float type, compiled for AVX2: the kernels'
/// blocking where a product is 8 lanes wide or more, the plain loop on the narrow
/// rest (so the f32 figure is a lower bound: the networks' kernels vectorise that
/// rest too). Every sum runs over its index in order, as the kernels' do.
macro_rules! fisher_prototype {
    ($module:ident, $t:ty, $lanes:expr) => {
        mod $module {
            pub type T = $t;
            const L: usize = $lanes;
            const R: usize = 4;
            pub const SIZES: [usize; 4] = [4, 32, 32, 2];

            /// out (rows x width) += a (rows x kdim) m (kdim x width).
            #[inline(always)]
            fn gemm(out: &mut [T], a: &[T], kdim: usize, m: &[T], width: usize) {
                let rows = out.len() / width;
                let (full, blocked) = (width / L * L, rows / R * R);
                for r in (0..blocked).step_by(R) {
                    for c in (0..full).step_by(L) {
                        let mut acc = [[0.0 as T; L]; R];
                        for (i, row) in acc.iter_mut().enumerate() {
                            row.copy_from_slice(&out[(r + i) * width + c..][..L]);
                        }
                        for k in 0..kdim {
                            let v: &[T; L] = m[k * width + c..][..L].try_into().unwrap();
                            for (i, row) in acc.iter_mut().enumerate() {
                                let coeff = a[(r + i) * kdim + k];
                                for j in 0..L {
                                    row[j] += coeff * v[j];
                                }
                            }
                        }
                        for (i, row) in acc.iter().enumerate() {
                            out[(r + i) * width + c..][..L].copy_from_slice(row);
                        }
                    }
                }
                for r in 0..rows {
                    let from = if r < blocked { full } else { 0 };
                    for c in from..width {
                        let mut s = out[r * width + c];
                        for k in 0..kdim {
                            s += a[r * kdim + k] * m[k * width + c];
                        }
                        out[r * width + c] = s;
                    }
                }
            }

            /// out (adim x bdim) += a' b, a (rows x adim), b (rows x bdim).
            #[inline(always)]
            fn gemm_tn(out: &mut [T], a: &[T], adim: usize, b: &[T], bdim: usize) {
                let rows = a.len() / adim;
                let full = bdim / L * L;
                for r0 in (0..rows).step_by(128) {
                    let r1 = (r0 + 128).min(rows);
                    for c in (0..full).step_by(L) {
                        for j in 0..adim {
                            let mut acc: [T; L] = out[j * bdim + c..][..L].try_into().unwrap();
                            for r in r0..r1 {
                                let (coeff, v) = (a[r * adim + j], &b[r * bdim + c..][..L]);
                                for x in 0..L {
                                    acc[x] += coeff * v[x];
                                }
                            }
                            out[j * bdim + c..][..L].copy_from_slice(&acc);
                        }
                    }
                    for j in 0..adim {
                        for c in full..bdim {
                            let mut s = out[j * bdim + c];
                            for r in r0..r1 {
                                s += a[r * adim + j] * b[r * bdim + c];
                            }
                            out[j * bdim + c] = s;
                        }
                    }
                }
            }

            fn transpose(m: &[T], rows: usize, cols: usize) -> Vec<T> {
                let mut t = vec![0.0; rows * cols];
                for r in 0..rows {
                    for c in 0..cols {
                        t[c * rows + r] = m[r * cols + c];
                    }
                }
                t
            }

            /// Layer l's (W, b) in a parameter vector laid out as `Dense`'s.
            fn layer(p: &[T], l: usize) -> (&[T], &[T]) {
                let mut at = 0;
                for k in 0..l {
                    at += SIZES[k] * SIZES[k + 1] + SIZES[k + 1];
                }
                let (i, o) = (SIZES[l], SIZES[l + 1]);
                (&p[at..at + i * o], &p[at + i * o..at + i * o + o])
            }

            /// One shard's part of F v, for its inputs `x` (rows x 4), hidden
            /// activations `h` and softmax outputs `p` from a forward pass: JVP,
            /// (diag p - p p') / batch_rows, VJP.
            ///
            /// # Safety
            /// The CPU must have AVX2.
            #[target_feature(enable = "avx2")]
            pub unsafe fn fisher_vector_product(
                params: &[T],
                x: &[T],
                h: [&[T]; 2],
                p: &[T],
                v: &[T],
                batch_rows: T,
            ) -> Vec<T> {
                let rows = x.len() / SIZES[0];
                // JVP: dz = input dW' + db + d(input) W', through tanh'.
                let mut d: Option<Vec<T>> = None;
                for l in 0..3 {
                    let (i, o) = (SIZES[l], SIZES[l + 1]);
                    let input = if l == 0 { x } else { h[l - 1] };
                    let (dw, db) = layer(v, l);
                    let mut dz: Vec<T> = db.repeat(rows);
                    gemm(&mut dz, input, i, &transpose(dw, o, i), o);
                    if let Some(d) = &d {
                        gemm(&mut dz, d, i, &transpose(layer(params, l).0, o, i), o);
                    }
                    if l < 2 {
                        for (z, hv) in dz.iter_mut().zip(h[l]) {
                            *z *= 1.0 - hv * hv;
                        }
                    }
                    d = Some(dz);
                }
                // The categorical Fisher on the logits' directions.
                let mut g = d.unwrap();
                let n = batch_rows;
                for (gr, pr) in g.chunks_exact_mut(2).zip(p.chunks_exact(2)) {
                    let dot = gr[0] * pr[0] + gr[1] * pr[1];
                    for (gv, pv) in gr.iter_mut().zip(pr) {
                        *gv = pv * (*gv - dot) / n;
                    }
                }
                // VJP back through the layers.
                let mut grad = vec![0.0; params.len()];
                let mut at = grad.len();
                for l in (0..3).rev() {
                    let (i, o) = (SIZES[l], SIZES[l + 1]);
                    if l < 2 {
                        for (gv, hv) in g.iter_mut().zip(h[l]) {
                            *gv *= 1.0 - hv * hv;
                        }
                    }
                    let input = if l == 0 { x } else { h[l - 1] };
                    at -= i * o + o;
                    let (gw, gb) = grad[at..at + i * o + o].split_at_mut(i * o);
                    gemm_tn(gw, &g, o, input, i);
                    for gr in g.chunks_exact(o) {
                        for (b, &gj) in gb.iter_mut().zip(gr) {
                            *b += gj;
                        }
                    }
                    if l > 0 {
                        let mut gx = vec![0.0; rows * i];
                        gemm(&mut gx, &g, o, layer(params, l).0, i);
                        g = gx;
                    }
                }
                grad
            }
        }
    };
}

fisher_prototype!(fisher_f64, f64, 8);
fisher_prototype!(fisher_f32, f32, 16);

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

/// The networks' own Fisher-vector product of the same MLP, in f64: what CG runs.
fn fisher_of_the_networks(
    net: &Dense,
    params: &[f64],
    x: &[f64],
    acts: &[Vec<f64>],
    p: &[f64],
    v: &[f64],
) -> Vec<f64> {
    let rows = x.len() / 4;
    let mut g = net.jvp(params, x, rows, acts, v, None);
    let n = ROWS as f64;
    for (gr, pr) in g.chunks_exact_mut(2).zip(p.chunks_exact(2)) {
        let dot = gr[0] * pr[0] + gr[1] * pr[1];
        for (gv, pv) in gr.iter_mut().zip(pr) {
            *gv = pv * (*gv - dot) / n;
        }
    }
    let mut grad = vec![0.0; params.len()];
    net.vjp(params, x, rows, acts, &g, &mut grad);
    grad
}

/// One shard of the batch as the update holds it: inputs, the forward pass's
/// activations and the softmax outputs.
struct Shard<T> {
    x: Vec<T>,
    h: [Vec<T>; 2],
    p: Vec<T>,
}

/// Adds each shard's vector in shard order, as the update does.
fn summed<T: Copy + std::ops::AddAssign>(parts: impl Iterator<Item = Vec<T>>) -> Vec<T> {
    let mut total: Option<Vec<T>> = None;
    for part in parts {
        match &mut total {
            None => total = Some(part),
            Some(t) => t.iter_mut().zip(&part).for_each(|(a, &b)| *a += b),
        }
    }
    total.expect("a shard")
}

fn fisher_vector_product(c: &mut Criterion) {
    let net = Dense::new(&fisher_f64::SIZES);
    let params = net.initial_parameters(3);
    let x = random(ROWS * 4, 4);
    let v = random(params.len(), 5);
    // The update's split: runs of 128 steps (`SHARD_STEPS`), each shard's Fisher
    // divided by the whole batch's rows.
    let shards: Vec<(Shard<f64>, Vec<Vec<f64>>)> = x
        .chunks(128 * 4)
        .map(|x| {
            let acts = net.forward(&params, x, x.len() / 4);
            let p = acts[2]
                .chunks_exact(2)
                .flat_map(|z| {
                    let m = z[0].max(z[1]);
                    let (a, b) = (math::exp(z[0] - m), math::exp(z[1] - m));
                    [a / (a + b), b / (a + b)]
                })
                .collect();
            let shard = Shard {
                x: x.to_vec(),
                h: [acts[0].clone(), acts[1].clone()],
                p,
            };
            (shard, acts)
        })
        .collect();
    let networks = || {
        summed(
            shards
                .iter()
                .map(|(s, acts)| fisher_of_the_networks(&net, &params, &s.x, acts, &s.p, &v)),
        )
    };
    let mut group = c.benchmark_group("precision");
    // Four 4000 x 32 x 32 products, the rest narrow.
    let flops = 2 * ROWS * (4 * 32 + 2 * 32 * 32 + 2 * 32 * 2) * 2;
    group.throughput(Throughput::Elements(flops as u64));
    let name = format!("fisher_vector_product_mlp_4_32_32_2_rows_{ROWS}_in_128");
    let theirs = networks();
    group.bench_function(format!("{name}/f64 networks"), |b| b.iter(networks));
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        let n = ROWS as f64;
        // SAFETY (each call): AVX2 was detected just above.
        let prototype = || {
            summed(shards.iter().map(|(s, _)| unsafe {
                fisher_f64::fisher_vector_product(&params, &s.x, [&s.h[0], &s.h[1]], &s.p, &v, n)
            }))
        };
        let mine = prototype();
        assert!(
            mine.iter()
                .zip(&theirs)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "the f64 prototype is not the networks' computation"
        );
        group.bench_function(format!("{name}/f64 prototype"), |b| b.iter(prototype));
        let single = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let (params32, v32) = (single(&params), single(&v));
        let shards32: Vec<Shard<f32>> = shards
            .iter()
            .map(|(s, _)| Shard {
                x: single(&s.x),
                h: [single(&s.h[0]), single(&s.h[1])],
                p: single(&s.p),
            })
            .collect();
        let prototype32 = || {
            summed(shards32.iter().map(|s| unsafe {
                fisher_f32::fisher_vector_product(
                    &params32,
                    &s.x,
                    [&s.h[0], &s.h[1]],
                    &s.p,
                    &v32,
                    n as f32,
                )
            }))
        };
        // How far f32 lands from f64, relative to the vector's size.
        let (mut err, mut norm) = (0.0f64, 0.0f64);
        for (a, b) in prototype32().iter().zip(&theirs) {
            err += (*a as f64 - b).powi(2);
            norm += b * b;
        }
        eprintln!(
            "f32 Fisher-vector product: relative error {:.2e}",
            (err / norm).sqrt()
        );
        group.bench_function(format!("{name}/f32 prototype"), |b| b.iter(prototype32));
    }
    group.finish();
}

criterion_group!(benches, product, fisher_vector_product);
criterion_main!(benches);
