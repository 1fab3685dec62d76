//! Which compiled copy of a hot loop runs: the CPU's widest vector level (portable,
//! AVX2, AVX-512), decided once, and `dispatched!`, which compiles one Rust function
//! three times, once per level. A loop compiled for a wider level only computes more
//! lanes at once: no fused multiply-add is enabled, so every copy gives the same bits
//! (the tests of each dispatched function compare the levels).

use std::sync::OnceLock;

/// Which compiled copy of the kernels runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Portable,
    Avx2,
    Avx512,
}

/// The widest level this CPU supports, decided once.
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Level::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Level::Avx2;
            }
        }
        Level::Portable
    })
}

/// Every level this CPU can run (for the tests that compare them).
pub fn available_levels() -> Vec<Level> {
    [Level::Portable, Level::Avx2, Level::Avx512]
        .into_iter()
        .filter(|&l| match l {
            Level::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        })
        .collect()
}

/// `pub fn $name(args) [-> T]` running `$portable` at [`level`], and `pub fn
/// $with(level, args)` at a given one: the same Rust compiled three times, for the
/// portable target, for AVX2 and for AVX-512. A level the CPU lacks runs the portable
/// copy.
macro_rules! dispatched {
    ($(#[$meta:meta])* pub fn $name:ident / $with:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)? => $portable:ident) => {
        $(#[$meta])*
        #[inline]
        pub fn $name($($arg: $ty),*) $(-> $ret)? {
            $with($crate::cpu::level(), $($arg),*)
        }

        /// As the function without `_with`, at `level`.
        pub fn $with(level: $crate::cpu::Level, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $portable($($arg),*)
                }
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $portable($($arg),*)
                }
                match level {
                    $crate::cpu::Level::Avx512 if std::arch::is_x86_feature_detected!("avx512f") => {
                        // SAFETY: the CPU supports AVX-512F, checked just above.
                        unsafe { avx512($($arg),*) }
                    }
                    $crate::cpu::Level::Avx2 if std::arch::is_x86_feature_detected!("avx2") => {
                        // SAFETY: the CPU supports AVX2, checked just above.
                        unsafe { avx2($($arg),*) }
                    }
                    _ => $portable($($arg),*),
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                let _ = level;
                $portable($($arg),*)
            }
        }
    };
}

pub(crate) use dispatched;
