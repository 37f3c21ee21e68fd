//! Shared by the fuzz targets: a reader that turns the fuzzer's bytes into values (running out
//! of bytes gives zeros, so every input is a valid program), and the fixture bundle.

use std::sync::OnceLock;

/// The tiny fixture bundle (random weights, every code path).
pub const TINY: &[u8] = include_bytes!("../../tests/fixtures/tiny.rsmt");

/// Reads values off the front of the fuzzer's input.
pub struct Reader<'a> {
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    pub fn new(data: &'a [u8]) -> Reader<'a> {
        Reader { data }
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    pub fn u8(&mut self) -> u8 {
        match self.data.split_first() {
            Some((&b, rest)) => {
                self.data = rest;
                b
            }
            None => 0,
        }
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    pub fn u64(&mut self) -> u64 {
        (self.u32() as u64) | ((self.u32() as u64) << 32)
    }
    pub fn bool(&mut self) -> bool {
        self.u8() & 1 == 1
    }
    /// A float biased toward what breaks code: NaN, infinities, signed zeros, the extremes,
    /// arbitrary bit patterns, and (most often) a small value in [-32.768, 32.767].
    pub fn f32(&mut self) -> f32 {
        match self.u8() % 16 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => -0.0,
            4 => f32::MAX,
            5 => f32::MIN_POSITIVE / 2.0, // subnormal
            6 => f32::from_bits(self.u32()),
            _ => self.u16() as i16 as f32 / 1000.0,
        }
    }
    /// The rest of the input.
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.data)
    }
}

/// The fixture's safetensors header (JSON) and the bytes after it.
pub fn tiny_parts() -> &'static (serde_json::Map<String, serde_json::Value>, &'static [u8]) {
    static PARTS: OnceLock<(serde_json::Map<String, serde_json::Value>, &'static [u8])> =
        OnceLock::new();
    PARTS.get_or_init(|| {
        let n = u64::from_le_bytes(TINY[..8].try_into().unwrap()) as usize;
        let header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&TINY[8..8 + n]).unwrap();
        (header, &TINY[8 + n..])
    })
}

/// A safetensors file from a header and its data.
pub fn safetensors(header: &serde_json::Map<String, serde_json::Value>, data: &[u8]) -> Vec<u8> {
    let h = serde_json::to_vec(header).unwrap();
    let mut out = Vec::with_capacity(8 + h.len() + data.len());
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(data);
    out
}

/// The fixture with its manifest replaced by `manifest`.
pub fn tiny_with_manifest(manifest: &str) -> Vec<u8> {
    let (header, data) = tiny_parts();
    let mut h = header.clone();
    h.get_mut("__metadata__")
        .and_then(|m| m.as_object_mut())
        .unwrap()
        .insert("rsmt.manifest".into(), manifest.into());
    safetensors(&h, data)
}
