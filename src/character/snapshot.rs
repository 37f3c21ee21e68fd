//! A character's whole state as a versioned blob, for rollback, replays and save games:
//! magic `RSMT`, blob version, kind, the model's fingerprint, the model's sizes, every saved
//! field of [`CharacterState`] and the advance clock in order, then a checksum of it all.
//! Little-endian throughout.

use glam::{Quat, Vec3};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

use super::Character;
use super::state::{CharacterState, Plan, RootMotion, Scratch, StepFlags, Transition};
use crate::clock::Clock;
use crate::error::{Error, Result, check_finite};
use crate::features::CONTEXT;
use crate::geometry::CanonicalFrame;
use crate::model::Model;
use crate::style::Style;

impl Character {
    /// A fingerprint of the model: manifest, graphs, built-in styles and starts.
    pub fn model_fingerprint(&self) -> u64 {
        *self
            .fingerprint
            .get_or_init(|| model_fingerprint(&self.state.model))
    }

    /// The whole character state as a versioned blob (magic `RSMT`, version, model fingerprint,
    /// every field, checksum). Restore it with [`Character::restore_state`] on a character of
    /// the same model.
    pub fn save_state(&self) -> Vec<u8> {
        let state = &self.state;
        let layout = state.layout();
        let mut w = Writer(Vec::with_capacity(
            1024 + 4 * (CONTEXT * layout.pose + 8 * layout.hidden),
        ));
        w.0.extend_from_slice(BLOB_MAGIC);
        w.u32(BLOB_VERSION);
        w.u32(BLOB_KIND_CHARACTER);
        w.u64(self.model_fingerprint());
        for d in self.blob_dims() {
            w.u32(d);
        }
        w.u64(state.seed);
        w.0.extend_from_slice(&state.rng.get_seed());
        w.u64(state.rng.get_stream());
        w.0.extend_from_slice(&state.rng.get_word_pos().to_le_bytes());
        w.f32(state.noise_scale);
        match &state.style {
            None => w.u8(0),
            Some(s) => match s.name() {
                Some(name) => {
                    w.u8(1);
                    w.u32(name.len() as u32);
                    w.0.extend_from_slice(name.as_bytes());
                }
                None => {
                    w.u8(2);
                    w.u32(s.style_frames() as u32);
                    for c in s.caches() {
                        w.f32s(c);
                    }
                }
            },
        }
        w.u32(state.head as u32);
        for g in state.generated {
            w.u8(g as u8);
        }
        w.f32s(&state.history);
        w.u8(state.has_carried as u8);
        w.f32s(&state.carried);
        w.u8(state.has_override as u8);
        w.f32s(&state.override_phase);
        let transition = &state.transition;
        w.u8(transition.active as u8);
        w.f32s(&transition.frame.yaw.to_array());
        w.f32s(&transition.frame.centre.to_array());
        w.f32(transition.frame.scale);
        w.u32(transition.len);
        w.u32(transition.k);
        w.u8(transition.clamped as u8);
        for v in [
            &transition.target_pos,
            &transition.target_rot,
            &transition.latent,
            &transition.eps,
            &transition.pos,
            &transition.vel,
            &transition.rot,
            &transition.phase,
            &transition.h,
            &transition.c,
        ] {
            w.f32s(v);
        }
        let plan = &state.plan;
        w.u8(plan.active as u8);
        w.f32s(&plan.target);
        w.f32s(&plan.target_prev);
        w.u32(plan.len);
        w.u8(plan.clamped as u8);
        w.f32s(&plan.eps);
        w.u8(plan.has_phase as u8);
        w.f32s(&plan.phase);
        w.u32(state.last_flags.0);
        w.f32s(&state.emitted_pos.to_array());
        w.f32s(&state.emitted_rot.to_array());
        w.f32s(&state.motion.delta_pos);
        w.f32s(&state.motion.delta_pos_local);
        w.f32(state.motion.delta_yaw);
        // Before the first advance (and after anything that resets it) the interpolation
        // frames are unused: zeros, so that the blob depends only on what the character does.
        let adv = &self.adv;
        w.u8(adv.ready as u8);
        if adv.ready {
            w.f64(adv.acc);
            w.f32s(&adv.prev);
            w.f32s(&adv.cur);
        } else {
            w.f64(0.0);
            for _ in 0..2 * adv.prev.len() {
                w.f32(0.0);
            }
        }
        let sum = checksum(&w.0);
        w.u64(sum);
        w.0
    }

    /// Restores a blob of [`Character::save_state`]. A blob of another model, another version,
    /// or a damaged one is an error and leaves the character untouched.
    pub fn restore_state(&mut self, blob: &[u8]) -> Result<()> {
        let (state, adv) = self.parse_state(blob)?;
        self.state = state;
        self.adv = adv;
        Ok(())
    }

    fn blob_dims(&self) -> [u32; 7] {
        let l = self.state.layout();
        [
            l.joints,
            l.pos_joints,
            l.phase,
            l.enc,
            l.hidden,
            l.style,
            CONTEXT,
        ]
        .map(|d| d as u32)
    }

    /// A new state (fresh work buffers, no arrival) and clock from a blob.
    fn parse_state(&self, blob: &[u8]) -> Result<(CharacterState, Clock)> {
        let bad = |m: &str| Error::InvalidArgument(format!("character state blob: {m}"));
        if blob.len() < 24 || &blob[..4] != BLOB_MAGIC {
            return Err(bad("not a character state (no RSMT magic)"));
        }
        let (body, tail) = blob.split_at(blob.len() - 8);
        let mut r = Reader { b: body, at: 4 };
        let version = r.u32()?;
        if version != BLOB_VERSION {
            return Err(Error::VersionMismatch(format!(
                "character state blob version {version}, this build reads {BLOB_VERSION}"
            )));
        }
        if r.u32()? != BLOB_KIND_CHARACTER {
            return Err(bad("not a character state"));
        }
        if u64::from_le_bytes(tail.try_into().expect("8 bytes")) != checksum(body) {
            return Err(bad("damaged (checksum mismatch)"));
        }
        if r.u64()? != self.model_fingerprint() {
            return Err(bad("saved from another model"));
        }
        for d in self.blob_dims() {
            if r.u32()? != d {
                return Err(bad("sizes do not match this model"));
            }
        }
        let model = &self.state.model;
        let l = model.layout();
        let n = l.pose;
        let seed = r.u64()?;
        let rng_seed: [u8; 32] = r.bytes(32)?.try_into().expect("32 bytes");
        let stream = r.u64()?;
        let word_pos = u128::from_le_bytes(r.bytes(16)?.try_into().expect("16 bytes"));
        let mut rng = ChaCha8Rng::from_seed(rng_seed);
        rng.set_stream(stream);
        rng.set_word_pos(word_pos);
        let noise_scale = r.f32()?;
        if !(noise_scale.is_finite() && noise_scale >= 0.0) {
            return Err(bad("bad noise scale"));
        }
        let style = match r.u8()? {
            0 => None,
            1 => {
                let len = r.u32()? as usize;
                let name = std::str::from_utf8(r.bytes(len)?).map_err(|_| bad("bad style name"))?;
                match &self.state.style {
                    Some(s) if s.name() == Some(name) => Some(s.clone()),
                    _ => Some(Style::builtin(model, name)?),
                }
            }
            2 => {
                let style_frames = r.u32()? as usize;
                if style_frames == 0 || style_frames > (1 << 20) {
                    return Err(bad("bad style frames"));
                }
                let mut caches: [Vec<f32>; 8] = Default::default();
                for (i, c) in caches.iter_mut().enumerate() {
                    *c = r.f32s(if i % 4 < 2 {
                        l.style
                    } else {
                        style_frames * l.style
                    })?;
                }
                Some(Style::from_parts(model, None, style_frames, caches)?)
            }
            _ => return Err(bad("bad style tag")),
        };
        let head = r.u32()? as usize;
        if head >= CONTEXT {
            return Err(bad("bad history head"));
        }
        let mut generated = [false; CONTEXT];
        for g in &mut generated {
            *g = r.flag()?;
        }
        let history = r.f32s(CONTEXT * n)?;
        let has_carried = r.flag()?;
        let carried = r.f32s(l.phase)?;
        let has_override = r.flag()?;
        let override_phase = r.f32s(l.phase)?;
        let mut transition = Transition::new(l);
        transition.active = r.flag()?;
        let y = r.f32s(4)?;
        let c = r.f32s(3)?;
        transition.frame = CanonicalFrame {
            yaw: Quat::from_xyzw(y[0], y[1], y[2], y[3]),
            centre: Vec3::new(c[0], c[1], c[2]),
            scale: r.f32()?,
        };
        transition.len = r.u32()?;
        transition.k = r.u32()?;
        transition.clamped = r.flag()?;
        if transition.active
            && !(transition.len >= 1
                && transition.k < transition.len
                && transition.len <= l.max_frames)
        {
            return Err(bad("bad transition counters"));
        }
        for v in [
            &mut transition.target_pos,
            &mut transition.target_rot,
            &mut transition.latent,
            &mut transition.eps,
            &mut transition.pos,
            &mut transition.vel,
            &mut transition.rot,
            &mut transition.phase,
            &mut transition.h,
            &mut transition.c,
        ] {
            let k = v.len();
            *v = r.f32s(k)?;
        }
        let plan = Plan {
            active: r.flag()?,
            target: r.f32s(n)?,
            target_prev: r.f32s(n)?,
            len: r.u32()?,
            clamped: r.flag()?,
            eps: r.f32s(l.noise)?,
            has_phase: r.flag()?,
            phase: r.f32s(l.phase)?,
        };
        if plan.active && !(plan.len >= l.min_frames && plan.len <= l.max_frames) {
            return Err(bad("bad planned duration"));
        }
        let last_flags = StepFlags(r.u32()?);
        if last_flags.0 & !StepFlags::ALL != 0 {
            return Err(bad("bad flags"));
        }
        let ep = r.f32s(3)?;
        let er = r.f32s(4)?;
        let motion = RootMotion {
            delta_pos: r.f32s(3)?.try_into().expect("3"),
            delta_pos_local: r.f32s(3)?.try_into().expect("3"),
            delta_yaw: r.f32()?,
        };
        let ready = r.flag()?;
        let acc = r.f64()?;
        if !(acc.is_finite() && (0.0..1.0).contains(&acc)) {
            return Err(bad("bad advance time"));
        }
        let adv = Clock {
            ready,
            acc,
            prev: r.f32s(n)?,
            cur: r.f32s(n)?,
            tmp: vec![0.0; n],
        };
        if r.at != body.len() {
            return Err(bad("trailing bytes"));
        }
        let state = CharacterState {
            model: model.clone(),
            style,
            seed,
            rng,
            noise_scale,
            history,
            head,
            generated,
            has_carried,
            carried,
            has_override,
            override_phase,
            transition,
            plan,
            last_flags,
            emitted_pos: Vec3::new(ep[0], ep[1], ep[2]),
            emitted_rot: Quat::from_xyzw(er[0], er[1], er[2], er[3]),
            motion,
            scratch: Scratch::new(l),
            arrival: None,
        };
        Ok((state, adv))
    }
}

const BLOB_MAGIC: &[u8; 4] = b"RSMT";
const BLOB_VERSION: u32 = 1;
const BLOB_KIND_CHARACTER: u32 = 1;

struct Writer(Vec<u8>);
impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v)
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn f32(&mut self, v: f32) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.f32(*x)
        }
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}
impl<'a> Reader<'a> {
    fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| Error::InvalidArgument("character state blob: truncated".into()))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.bytes(1)?[0])
    }
    fn flag(&mut self) -> Result<bool> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(Error::InvalidArgument(
                "character state blob: bad flag byte".into(),
            )),
        }
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.bytes(4)?.try_into().expect("4")))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.bytes(8)?.try_into().expect("8")))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.bytes(8)?.try_into().expect("8")))
    }
    fn f32(&mut self) -> Result<f32> {
        let v = f32::from_le_bytes(self.bytes(4)?.try_into().expect("4"));
        if v.is_finite() {
            Ok(v)
        } else {
            Err(Error::NotFinite("character state blob: a value".into()))
        }
    }
    fn f32s(&mut self, k: usize) -> Result<Vec<f32>> {
        let raw = self.bytes(
            k.checked_mul(4)
                .ok_or_else(|| Error::InvalidArgument("blob size".into()))?,
        )?;
        let v: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        check_finite("character state blob", &v)?;
        Ok(v)
    }
}

/// A fast 64-bit hash (8-byte words, multiply–xorshift), for fingerprints and checksums.
fn hash_bytes(mut h: u64, data: &[u8]) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut words = data.chunks_exact(8);
    for w in &mut words {
        h = (h ^ u64::from_le_bytes(w.try_into().expect("8"))).wrapping_mul(K);
        h ^= h >> 29;
    }
    for &b in words.remainder() {
        h = (h ^ b as u64).wrapping_mul(K);
        h ^= h >> 29;
    }
    (h ^ data.len() as u64).wrapping_mul(K)
}

fn checksum(data: &[u8]) -> u64 {
    hash_bytes(0x5253_4D54_0000_0001, data)
}

/// Fingerprint of a model's content: the manifest (as JSON), every graph, built-in style and start.
pub fn model_fingerprint(model: &Model) -> u64 {
    let b = model.bundle();
    let mut h = hash_bytes(
        0x5253_4D54,
        serde_json::to_string(b.manifest())
            .unwrap_or_default()
            .as_bytes(),
    );
    for name in ["style", "target", "step", "phase", "pae"] {
        if let Some(g) = b.graph_bytes(name) {
            h = hash_bytes(h ^ name.len() as u64, g);
        }
    }
    for (_, s) in b.styles() {
        for t in &s.tensors {
            for x in t {
                h = (h ^ x.to_bits() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            }
        }
    }
    for (_, c) in b.starts() {
        for x in &c.poses {
            h = (h ^ x.to_bits() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::character::Start;
    use crate::model::test_fixture as model;

    #[test]
    fn damaged_or_foreign_blobs_are_rejected() {
        let m = model();
        let mut c = Character::new(m, Start::Builtin("walk"), 1).unwrap();
        let blob = c.save_state();
        let mut bad = blob.clone();
        bad[100] ^= 1;
        assert!(c.restore_state(&bad).is_err());
        assert!(c.restore_state(&blob[..blob.len() - 1]).is_err());
        assert!(c.restore_state(b"RSMT").is_err());
        let mut v2 = blob.clone();
        v2[4] = 2;
        assert!(matches!(
            c.restore_state(&v2),
            Err(Error::VersionMismatch(_))
        ));
        // another fingerprint, valid checksum
        let mut other = blob.clone();
        other[12] ^= 0xff;
        let body = other.len() - 8;
        let sum = checksum(&other[..body]);
        other[body..].copy_from_slice(&sum.to_le_bytes());
        let e = c.restore_state(&other).unwrap_err();
        assert!(e.to_string().contains("another model"), "{e}");
        c.restore_state(&blob).unwrap();
        assert_eq!(c.save_state(), blob);
    }
}
