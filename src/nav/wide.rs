//! The filter's dense inner loops, compiled a second time for AVX2 and chosen at run time.
//!
//! The covariance time and measurement updates ([`super::ekf`]'s `propagate` and `joseph`:
//! row updates `acc += v · row` over 12 lanes) and the clock-offset regression
//! ([`super::clock_offset`]: five weighted sums over ≈ 1800 pairs, three iterations every
//! second) are
//! most of the filter's instructions. The baseline x86-64 target has 2-lane SSE2 vectors; on
//! a CPU with AVX2 the same loops run on 4 lanes. A binary built for x86-64-v3 would not start
//! on the Atom-class and older in-vehicle computers canav also targets, so the kernels are
//! built both ways and the wrapper that [`dispatch!`] defines picks one per call (the CPU check
//! is a cached load).
//!
//! **Why the result is the same double for double.** Rust never contracts `a * b + c` into a
//! fused multiply-add, and only `avx2` is enabled here, not `fma`: each lane performs the same
//! IEEE-754 multiply, add, compare or bit operation as before, in the same order, only more of
//! them per instruction. The unit tests of the kernels run through the wrappers and compare with
//! nalgebra's baseline-compiled dense products exactly; on the 31-min simulated drive and the
//! real RAV4 drive the replay's `solution.csv` is byte-identical to the baseline build's.
//!
//! Measured on the 31-min simulated drive (callgrind, default system): 4.58 G instructions
//! with the baseline kernels; see docs/performance.md for the figures with these.

/// Defines `fn $name(args) -> ret` that runs `$kernel(args)` compiled for AVX2 when the CPU
/// has it, and as built otherwise. `$kernel` must be `#[inline(always)]`, so that its body
/// (and the `#[inline(always)]` helpers it calls) is compiled into the AVX2 copy; a closure
/// would not do, because the compiler inlines a closure's body into it first and then finds
/// the closure too large to inline into the AVX2 function, leaving it baseline code.
macro_rules! dispatch {
    (
        $(#[$attr:meta])*
        $vis:vis fn $name:ident $([$($generics:tt)*])? ($($arg:ident: $ty:ty),* $(,)?)
            $(-> $ret:ty)? => $kernel:path
    ) => {
        $(#[$attr])*
        $vis fn $name $(<$($generics)*>)? ($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2 $(<$($generics)*>)? ($($arg: $ty),*) $(-> $ret)? {
                    $kernel($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: `avx2` may only run where the CPU has AVX2, which the line above
                    // checked (`is_x86_feature_detected!` reads CPUID once and caches it).
                    #[allow(unsafe_code)]
                    return unsafe { avx2($($arg),*) };
                }
            }
            $kernel($($arg),*)
        }
    };
}
pub(crate) use dispatch;
