//! A glTF asset in memory: the document (`gltf-json`'s model, validated by `gltf` when read)
//! and the bytes of its buffers and of its file-referenced images, read from `.glb` or `.gltf`
//! (external files and data URIs) and written back as one self-contained `.glb`, or a `.gltf`
//! with one `.bin` beside it.

use std::path::Path;

use base64::Engine;
use gltf_json as json;
use json::accessor::ComponentType::F32;
use json::validation::{Checked::Valid, USize64};

use super::GltfError;

/// A glTF asset with its binary data.
#[derive(Clone, Debug)]
pub struct Asset {
    pub root: json::Root,
    /// Per buffer: its bytes (exactly `byteLength` of them).
    pub buffers: Vec<Vec<u8>>,
    /// Per image: the bytes of an image the file refers to by a relative URI, packed into the
    /// binary when the asset is written (so the output needs no file beside it).
    images: Vec<Option<Vec<u8>>>,
}

fn err(msg: impl Into<String>) -> GltfError {
    GltfError(msg.into())
}

/// One line from the `gltf` crate's error (validation errors name each JSON path).
fn gltf_error(e: ::gltf::Error) -> GltfError {
    match e {
        ::gltf::Error::Validation(list) => {
            let items: Vec<String> = list
                .iter()
                .take(4)
                .map(|(path, e)| format!("{path}: {e}"))
                .collect();
            let more = if list.len() > 4 {
                format!(" and {} more", list.len() - 4)
            } else {
                String::new()
            };
            err(format!("invalid glTF: {}{more}", items.join("; ")))
        }
        e => err(format!("not a readable glTF file: {e}")),
    }
}

/// `root` validated by the `gltf` crate, after the checks its validation (1.4) skips or makes
/// too late: an animation channel's target (its node index, and its path, which the crate
/// unwraps when read), and a primitive's attribute accessors (its POSITION accessor is read
/// before its index is checked).
fn validated(root: json::Root) -> Result<::gltf::Document, GltfError> {
    let bad = |what: String| Err(err(format!("invalid glTF: {what} is out of range")));
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            if ch.target.node.value() >= root.nodes.len() {
                return bad(format!("animations[{a}].channels[{c}].target.node"));
            }
            if !matches!(ch.target.path, Valid(_)) {
                return Err(err(format!(
                    "invalid glTF: animations[{a}].channels[{c}].target.path is not one of \
                     translation, rotation, scale, weights"
                )));
            }
        }
    }
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if prim
                .attributes
                .values()
                .any(|i| i.value() >= root.accessors.len())
            {
                return bad(format!("meshes[{m}].primitives[{p}].attributes"));
            }
        }
    }
    ::gltf::Document::from_json(root).map_err(gltf_error)
}

/// The payload of a `data:` URI, or `None` for any other URI.
fn data_uri(uri: &str) -> Option<Result<Vec<u8>, GltfError>> {
    let rest = uri.strip_prefix("data:")?;
    Some(match rest.split_once(";base64,") {
        Some((_, b64)) => base64::engine::general_purpose::STANDARD
            .decode(b64)
            .map_err(|e| err(format!("a data URI is not valid base64: {e}"))),
        None => Err(err("a data URI is not base64-encoded")),
    })
}

/// A relative URI's file, below `dir`.
fn uri_file(uri: &str, dir: Option<&Path>, what: &str) -> Result<Vec<u8>, GltfError> {
    if uri.contains("://") || uri.starts_with('/') {
        return Err(err(format!(
            "{what} refers to {uri:?}: only data URIs and relative file names are read"
        )));
    }
    let dir = dir.ok_or_else(|| {
        err(format!(
            "{what} refers to the file {uri:?}, and this asset has no folder to read it from"
        ))
    })?;
    let path = dir.join(percent_decoded(uri));
    std::fs::read(&path).map_err(|e| err(format!("{what}: cannot read {}: {e}", path.display())))
}

/// A URI's `%XX` escapes decoded (a malformed escape is kept as written).
fn percent_decoded(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = b
            .get(i + 1..i + 3)
            .and_then(|h| std::str::from_utf8(h).ok());
        match hex
            .filter(|_| b[i] == b'%')
            .and_then(|h| u8::from_str_radix(h, 16).ok())
        {
            Some(v) => {
                out.push(v);
                i += 3;
            }
            None => {
                out.push(b[i]);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// A file name as a relative URI: everything but letters, digits and `-._~` escaped.
fn percent_encoded(name: &str) -> String {
    name.bytes()
        .map(|c| match c {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => {
                (c as char).to_string()
            }
            _ => format!("%{c:02X}"),
        })
        .collect()
}

impl Asset {
    /// An asset from its JSON document, with no data yet.
    pub fn new(root: json::Root) -> Asset {
        let images = vec![None; root.images.len()];
        Asset {
            root,
            buffers: Vec::new(),
            images,
        }
    }

    /// Reads a `.glb` or `.gltf` file; external buffers and images are read relative to it.
    pub fn read(path: &Path) -> Result<Asset, GltfError> {
        let bytes =
            std::fs::read(path).map_err(|e| err(format!("cannot read {}: {e}", path.display())))?;
        Asset::from_slice(&bytes, path.parent())
    }

    /// Parses and validates glTF (JSON or GLB) bytes and loads their buffers: the GLB's binary
    /// chunk, data URIs, and files relative to `dir`. A buffer shorter than its `byteLength` is
    /// an error.
    pub fn from_slice(bytes: &[u8], dir: Option<&Path>) -> Result<Asset, GltfError> {
        let ::gltf::Gltf { document, blob } =
            ::gltf::Gltf::from_slice_without_validation(bytes).map_err(gltf_error)?;
        let document = validated(document.into_json())?;
        let mut buffers = Vec::with_capacity(document.buffers().len());
        for b in document.buffers() {
            let what = format!("buffer {}", b.index());
            let mut data = match b.source() {
                ::gltf::buffer::Source::Bin => blob.clone().ok_or_else(|| {
                    err(format!(
                        "{what} is the GLB binary chunk, and the file has none"
                    ))
                })?,
                ::gltf::buffer::Source::Uri(uri) => match data_uri(uri) {
                    Some(d) => d.map_err(|e| err(format!("{what}: {e}")))?,
                    None => uri_file(uri, dir, &what)?,
                },
            };
            if data.len() < b.length() {
                return Err(err(format!(
                    "broken buffer: {what} holds {} bytes where its byteLength says {}; the file \
                     is truncated or was written wrongly",
                    data.len(),
                    b.length()
                )));
            }
            data.truncate(b.length());
            buffers.push(data);
        }
        let mut images = Vec::with_capacity(document.images().len());
        for im in document.images() {
            images.push(match im.source() {
                ::gltf::image::Source::Uri { uri, .. } if data_uri(uri).is_none() => {
                    Some(uri_file(uri, dir, &format!("image {}", im.index()))?)
                }
                _ => None,
            });
        }
        Ok(Asset {
            root: document.into_json(),
            buffers,
            images,
        })
    }

    /// The document, validated, for reading through the `gltf` crate.
    pub fn document(&self) -> Result<::gltf::Document, GltfError> {
        validated(self.root.clone())
    }

    /// Adds a buffer holding `data` (written into the one binary with the rest).
    pub fn push_buffer(&mut self, data: Vec<u8>) -> json::Index<json::Buffer> {
        let index = self.root.push(json::Buffer {
            byte_length: USize64::from(data.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        self.buffers.push(data);
        index
    }

    /// Adds a tightly packed f32 accessor over `values` (`count × components` floats) in a
    /// view of `buffer` at `offset` bytes, with its min and max (animation inputs and
    /// positions need them).
    pub fn push_f32_accessor(
        &mut self,
        buffer: json::Index<json::Buffer>,
        offset: usize,
        values: &[f32],
        type_: json::accessor::Type,
    ) -> json::Index<json::Accessor> {
        let width = type_.multiplicity();
        let (mut lo, mut hi) = (vec![f32::INFINITY; width], vec![f32::NEG_INFINITY; width]);
        for v in values.chunks_exact(width) {
            for (c, &x) in v.iter().enumerate() {
                lo[c] = lo[c].min(x);
                hi[c] = hi[c].max(x);
            }
        }
        let a = self.push_accessor(buffer, offset, values.len() / width, F32, type_);
        let acc = &mut self.root.accessors[a.value()];
        acc.min = Some(json::Value::from(lo));
        acc.max = Some(json::Value::from(hi));
        a
    }

    /// Adds a tightly packed accessor of `count` elements of `component × type_` in a view of
    /// `buffer` at `offset` bytes.
    pub fn push_accessor(
        &mut self,
        buffer: json::Index<json::Buffer>,
        offset: usize,
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
    ) -> json::Index<json::Accessor> {
        let view = self.root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(count * type_.multiplicity() * component.size()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: None,
            extensions: None,
            extras: Default::default(),
        });
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min: None,
            max: None,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    /// Every buffer and file-referenced image packed into one binary (each part at a multiple
    /// of 16 bytes, so every view keeps its alignment), and the document pointing into it as
    /// buffer 0 with `uri`.
    fn packed(&self, uri: Option<String>) -> Result<(json::Root, Vec<u8>), GltfError> {
        let mut root = self.root.clone();
        let mut bin = Vec::new();
        let put = |bin: &mut Vec<u8>, data: &[u8]| {
            bin.resize(bin.len().next_multiple_of(16), 0);
            let at = bin.len();
            bin.extend_from_slice(data);
            at
        };
        let starts: Vec<usize> = self.buffers.iter().map(|b| put(&mut bin, b)).collect();
        for v in &mut root.buffer_views {
            let at = starts[v.buffer.value()];
            v.byte_offset = Some(USize64::from(
                at + v.byte_offset.map_or(0, |o| o.0 as usize),
            ));
            v.buffer = json::Index::new(0);
        }
        for (i, data) in self.images.iter().enumerate() {
            let Some(data) = data else { continue };
            let uri = root.images[i].uri.take().unwrap_or_default();
            let lower = uri.to_ascii_lowercase();
            let mime = if lower.ends_with(".png") {
                "image/png"
            } else if lower.ends_with(".jpg") || lower.ends_with(".jpeg") {
                "image/jpeg"
            } else {
                return Err(err(format!(
                    "image {i} ({uri:?}) is neither PNG nor JPEG: it cannot be packed into the output"
                )));
            };
            let at = put(&mut bin, data);
            let view = root.push(json::buffer::View {
                buffer: json::Index::new(0),
                byte_length: USize64::from(data.len()),
                byte_offset: Some(USize64::from(at)),
                byte_stride: None,
                name: None,
                target: None,
                extensions: None,
                extras: Default::default(),
            });
            root.images[i].buffer_view = Some(view);
            root.images[i].mime_type = Some(json::image::MimeType(mime.into()));
        }
        bin.resize(bin.len().next_multiple_of(4), 0);
        root.buffers = if bin.is_empty() {
            Vec::new()
        } else {
            vec![json::Buffer {
                byte_length: USize64::from(bin.len()),
                name: None,
                uri,
                extensions: None,
                extras: Default::default(),
            }]
        };
        // What goes out must read back.
        validated(root.clone())?;
        Ok((root, bin))
    }

    /// The asset as one binary glTF (`.glb`).
    pub fn to_glb(&self) -> Result<Vec<u8>, GltfError> {
        let (root, bin) = self.packed(None)?;
        let json = json::serialize::to_vec(&root).map_err(|e| err(e.to_string()))?;
        let glb = ::gltf::binary::Glb {
            header: ::gltf::binary::Header {
                magic: *b"glTF",
                version: 2,
                // to_vec computes the length itself.
                length: 0,
            },
            json: json.into(),
            bin: (!bin.is_empty()).then(|| bin.into()),
        };
        glb.to_vec().map_err(|e| err(e.to_string()))
    }

    /// The asset as JSON glTF with its binary in `bin_name` (a file beside it): the JSON text
    /// and the binary's bytes.
    pub fn to_gltf(&self, bin_name: &str) -> Result<(String, Vec<u8>), GltfError> {
        let (root, bin) = self.packed(Some(bin_name.to_string()))?;
        let text = json::serialize::to_string_pretty(&root).map_err(|e| err(e.to_string()))?;
        Ok((text, bin))
    }

    /// Writes the asset as `path`: `.glb`, or `.gltf` with `<stem>.bin` beside it.
    pub fn write(&self, path: &Path) -> Result<(), GltfError> {
        let io = |p: &Path, e: std::io::Error| err(format!("cannot write {}: {e}", p.display()));
        if is_glb(path) {
            let bytes = self.to_glb()?;
            std::fs::write(path, bytes).map_err(|e| io(path, e))
        } else {
            let bin_path = path.with_extension("bin");
            let bin_name = bin_path
                .file_name()
                .and_then(|n| n.to_str())
                .ok_or_else(|| err(format!("{}: not a usable file name", path.display())))?
                .to_string();
            let (text, bin) = self.to_gltf(&percent_encoded(&bin_name))?;
            std::fs::write(&bin_path, bin).map_err(|e| io(&bin_path, e))?;
            std::fs::write(path, text).map_err(|e| io(path, e))
        }
    }
}

/// Whether `path` names a binary glTF (`.glb`, any case).
pub fn is_glb(path: &Path) -> bool {
    has_extension(path, "glb")
}

/// Whether `path` names a glTF file, binary or JSON (`.glb` or `.gltf`, any case).
pub fn is_gltf(path: &Path) -> bool {
    is_glb(path) || has_extension(path, "gltf")
}

fn has_extension(path: &Path, ext: &str) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(ext))
}
