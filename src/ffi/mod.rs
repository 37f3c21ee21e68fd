//! The C API: the only unsafe layer. `include/rsmt.h` is generated from this module by
//! cbindgen (build.rs); every `pub` item here is part of the ABI.
//!
//! Conventions (docs/ARCHITECTURE.md §5, the header's sections):
//! - every function returns `rsmt_status` unless it cannot fail; every body runs inside
//!   `ffi_boundary!` (a caught panic becomes `RSMT_STATUS_PANIC`);
//! - handles are opaque `uint64_t`s (`handles.rs`); 0 is the null handle;
//! - pointers are checked through `ptr.rs` (NULL → `RSMT_STATUS_NULL_ARGUMENT`, misaligned →
//!   `RSMT_STATUS_INVALID_ARGUMENT`); out-parameters are written only on success;
//! - strings out use the two-call pattern (`buf`, `len`, `needed`).

use std::ffi::c_char;

pub mod abi;
pub mod character;
pub mod clock;
pub mod handles;
pub mod job;
pub mod model;
pub mod panic;
pub mod pool;
pub mod ptr;
pub mod retarget;
pub mod status;
pub mod style;

pub use status::RsmtStatus;

/// A model handle: an immutable, shareable network bundle. 0 is the null handle.
pub type RsmtModel = u64;
/// A style handle: encoded style caches, immutable and shareable. 0 is the null handle.
pub type RsmtStyle = u64;
/// A character handle: one animated instance with its own state. 0 is the null handle.
pub type RsmtCharacter = u64;
/// A retarget handle: a user rig matched to a model's joints, immutable and shareable. 0 is the
/// null handle.
pub type RsmtRetarget = u64;
/// A batch job handle: one batch step or advance cut into parts that the host's worker
/// threads run (`rsmt_create_batch_job`). 0 is the null handle. (ABI 1.6)
pub type RsmtBatchJob = u64;

/// ABI major version: bumped on any incompatible change to this header.
pub const RSMT_ABI_VERSION_MAJOR: u32 = 1;
/// ABI minor version: bumped when functions or struct fields are added compatibly.
pub const RSMT_ABI_VERSION_MINOR: u32 = 6;
/// `(major << 16) | minor` of the header; compare with `rsmt_abi_version()` at start-up: the
/// majors must be equal and the library's minor at least the header's.
pub const RSMT_ABI_VERSION: u32 = 0x0001_0006;

const _: () = assert!(RSMT_ABI_VERSION == (RSMT_ABI_VERSION_MAJOR << 16) | RSMT_ABI_VERSION_MINOR);

/// The library's ABI version, `(major << 16) | minor` (compare with `RSMT_ABI_VERSION`).
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_abi_version() -> u32 {
    RSMT_ABI_VERSION
}

/// Static, NUL-terminated library version, e.g. "0.1.0 (tract-onnx 0.23.10)". Never NULL; do
/// not free.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_version_string() -> *const c_char {
    const V: &str = concat!(env!("CARGO_PKG_VERSION"), " (tract-onnx 0.23.10)\0");
    V.as_ptr().cast()
}

/// Destroys every model, style, retarget map, character and batch job at once (for engine domain
/// reloads). All handles become stale. Must not run concurrently with other calls that use
/// those handles.
#[unsafe(no_mangle)]
pub extern "C" fn rsmt_destroy_all() -> RsmtStatus {
    panic::ffi_boundary!({
        destroy_all();
        Ok(())
    })
}

/// Whether `h` is a live handle of any kind (for telling a wrong-kind handle from a stale one).
pub(crate) fn is_live_handle(h: handles::RawHandle) -> bool {
    let (kind, _, _) = handles::unpack(h);
    match handles::HandleKind::from_u8(kind) {
        Some(handles::HandleKind::Model) => model::MODELS.is_live(h),
        Some(handles::HandleKind::Style) => style::STYLES.is_live(h),
        Some(handles::HandleKind::Character) => character::CHARACTERS.is_live(h),
        Some(handles::HandleKind::Retarget) => retarget::RETARGETS.is_live(h),
        Some(handles::HandleKind::BatchJob) => job::JOBS.is_live(h),
        None => false,
    }
}

/// Clears every registry, dependants first. Objects still referenced elsewhere (a batch in
/// flight on another thread) are freed when that reference goes.
pub fn destroy_all() {
    // Batch jobs (they hold characters), characters, then retarget maps and styles, then
    // models. Each registry's objects are dropped after its lock is released (`clear` returns
    // them).
    drop(job::JOBS.clear());
    drop(character::CHARACTERS.clear());
    drop(retarget::RETARGETS.clear());
    drop(style::STYLES.clear());
    drop(model::MODELS.clear());
    pool::release_batch_engines(true);
}
