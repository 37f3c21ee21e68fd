//! Soak (ignored by default; run with `cargo test --release --test c_api -- --ignored
//! --nocapture soak`): characters re-targeted continually for 100 000 frames each. The resident
//! set size must stay flat (measured after a warm-up and at the end), no pose may hold a NaN or
//! an infinity, and the root must stay within a sane range of where the targets lead it.
//! The model is the shipped default model (models/default.rsmt), whose roots follow their
//! targets, or `RSMT_SOAK_BUNDLE`; the tiny random fixture (`RSMT_SOAK_BUNDLE=tiny`)
//! drifts where its random weights take it, so for it only the per-frame bound applies.
//! `RSMT_SOAK_FRAMES` and `RSMT_SOAK_CHARACTERS` change the length and the crowd. It measures
//! the whole process, so it holds the registries exclusively (tests/common/capi.rs).

use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::rsmt_load_model;

use crate::common::capi::*;

/// Resident set size in KiB (Linux: /proc/self/statm); None elsewhere.
fn rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4)
}

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[test]
#[ignore = "a long soak; run on demand (see the file's docs)"]
fn continual_retargeting_for_100k_frames() {
    let _g = exclusive();
    let frames = env("RSMT_SOAK_FRAMES", 100_000);
    let count = env("RSMT_SOAK_CHARACTERS", 8);
    let bundle = std::env::var("RSMT_SOAK_BUNDLE")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.rsmt").into());
    let (m, radius) = if bundle == "tiny" {
        (load(), f32::INFINITY)
    } else {
        let path = std::ffi::CString::new(bundle.as_str()).unwrap();
        let mut m = 0;
        ok(unsafe { rsmt_load_model(path.as_ptr(), &mut m) });
        (m, 10.0)
    };
    let n = model_info(m).pose_floats as usize;
    let mut last = vec![f32::NAN; count * 3];
    let mut worst_move = 0.0f32;
    let chars: Vec<u64> = (0..count).map(|i| character(m, i as u64, 0)).collect();
    let mut poses = vec![0.0f32; count * n];
    let mut st = vec![S::Panic; count];
    let mut flags = vec![0u32; count];
    // Each character walks toward targets on a circle of radius 3 m around the origin, a new
    // one every 7 to 40 frames (often mid-transition), so the root must stay near it.
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut next = |k: u64| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng % k
    };
    let mut retarget_at = vec![0usize; count];
    let mut worst_radius = 0.0f32;
    let mut rss_warm = None;
    let t0 = std::time::Instant::now();
    for f in 0..frames {
        ok(unsafe {
            rsmt_step_batch(
                chars.as_ptr(),
                count,
                poses.as_mut_ptr(),
                n,
                flags.as_mut_ptr(),
                st.as_mut_ptr(),
            )
        });
        for (i, &c) in chars.iter().enumerate() {
            let p = &poses[i * n..(i + 1) * n];
            assert!(
                p.iter().all(|v| v.is_finite()),
                "frame {f} character {i}: {p:?}"
            );
            let r = (p[0] * p[0] + p[2] * p[2]).sqrt();
            worst_radius = worst_radius.max(r);
            assert!(
                r < radius && p[1].abs() < 5.0,
                "frame {f} character {i}: root at {:?}",
                &p[..3]
            );
            // At most 0.5 m a frame (15 m/s at 30 fps), for any model.
            let step = (0..3)
                .map(|k| (p[k] - last[i * 3 + k]).powi(2))
                .sum::<f32>()
                .sqrt();
            if step.is_finite() {
                worst_move = worst_move.max(step);
                assert!(
                    step < 0.5,
                    "frame {f} character {i}: the root jumped {step} m"
                );
            }
            last[i * 3..i * 3 + 3].copy_from_slice(&p[..3]);
            if f == retarget_at[i] {
                let a = next(6283) as f32 / 1000.0;
                let goal = [3.0 * a.cos() - p[0], 0.0, 3.0 * a.sin() - p[2]];
                let target = moved(p, goal[0], goal[2]);
                retarget(c, &target, 0.4 + next(100) as f32 / 100.0);
                retarget_at[i] = f + 7 + next(34) as usize;
            }
        }
        if f == frames / 10 {
            rss_warm = rss_kib();
        }
        if f % 10_000 == 0 {
            println!(
                "soak: frame {f}, RSS {:?} KiB, {:.0} s",
                rss_kib(),
                t0.elapsed().as_secs_f64()
            );
        }
    }
    let rss_end = rss_kib();
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "soak: {count} characters × {frames} frames in {secs:.1} s ({:.0} character-frames/s); \
         RSS after warm-up {rss_warm:?} KiB, at the end {rss_end:?} KiB; farthest root {worst_radius:.2} m, \
         largest root move in a frame {worst_move:.3} m ({bundle})",
        (count * frames) as f64 / secs
    );
    if let (Some(a), Some(b)) = (rss_warm, rss_end) {
        assert!(b <= a + 2048, "RSS grew from {a} to {b} KiB");
    }
    for c in chars {
        ok(rsmt_destroy_character(c));
    }
}
