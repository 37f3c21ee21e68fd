//! The fuzz targets' bodies (fuzz/src/lib.rs) over their committed seeds (fuzz/seeds/<target>/),
//! in the normal test suite, without libFuzzer: every seed, and every input a fuzzer ever found
//! a crash with (saved there as a regression seed), must run clean here too. It lives in the CLI
//! crate because two bodies, `bvh` and `gltf`, read files with the CLI's readers (`rsmt_cli`).

#[allow(dead_code, unused_imports)]
#[path = "../../fuzz/src/lib.rs"]
mod fuzz;

fn replay(target: &str, run: fn(&[u8])) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/seeds")
        .join(target);
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = e.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        println!("{target}: {}", path.display());
        run(&bytes);
        n += 1;
    }
    assert!(n > 0, "no seeds in {}", dir.display());
}

#[test]
fn bundle_seeds() {
    replay("bundle", fuzz::bundle::run);
}

#[test]
fn manifest_seeds() {
    replay("manifest", fuzz::manifest::run);
}

#[test]
fn bvh_seeds() {
    replay("bvh", fuzz::bvh::run);
}

#[test]
fn gltf_seeds() {
    replay("gltf", fuzz::gltf::run);
}

#[test]
fn style_clip_seeds() {
    replay("style_clip", fuzz::style_clip::run);
}

#[test]
fn sequence_seeds() {
    replay("sequence", fuzz::sequence::run);
}

/// Blind random mutations of the seeds (bit flips, byte overwrites, inserts, cuts), no coverage
/// feedback: a smoke run where libFuzzer is not available. Ignored by default; run with
/// `cargo test --test fuzz_seeds -- --ignored --nocapture` (`RSMT_MUTATIONS` inputs per target,
/// default 20 000; `RSMT_MUTATE_TARGETS` a comma list).
#[test]
#[ignore = "a long smoke run; see the docs"]
fn mutated_seeds() {
    let per: usize = std::env::var("RSMT_MUTATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let only = std::env::var("RSMT_MUTATE_TARGETS").unwrap_or_default();
    let targets: [(&str, fn(&[u8])); 5] = [
        ("bvh", fuzz::bvh::run),
        ("bundle", fuzz::bundle::run),
        ("style_clip", fuzz::style_clip::run),
        ("sequence", fuzz::sequence::run),
        ("manifest", fuzz::manifest::run),
    ];
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for (target, run) in targets {
        if !only.is_empty() && !only.split(',').any(|t| t == target) {
            continue;
        }
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fuzz/seeds")
            .join(target);
        let seeds: Vec<Vec<u8>> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| std::fs::read(e.unwrap().path()).unwrap())
            .collect();
        let t0 = std::time::Instant::now();
        for _ in 0..per {
            let mut b = seeds[next() as usize % seeds.len()].clone();
            for _ in 0..1 + next() % 8 {
                let at = if b.is_empty() {
                    0
                } else {
                    next() as usize % b.len()
                };
                match next() % 5 {
                    0 if !b.is_empty() => b[at] ^= 1 << (next() % 8),
                    1 if !b.is_empty() => b[at] = next() as u8,
                    2 => b.insert(at, next() as u8),
                    3 if !b.is_empty() => b.truncate(at),
                    _ if !b.is_empty() => {
                        let v = [0u8, 0xff, b'0', b'9', b'-', b'e', b'"', b'{', b'['];
                        b[at] = v[next() as usize % v.len()];
                    }
                    _ => b.push(next() as u8),
                }
            }
            run(&b);
        }
        println!(
            "mutated {target}: {per} inputs in {:.1} s",
            t0.elapsed().as_secs_f64()
        );
    }
}
