//! The runtime through its Rust API, one test binary: the bundle reader and network loading
//! (`bundle`), compact weights against f32 (`compact_weights`), the four coordinate conventions
//! (`conventions`), the golden roll-outs against PyTorch (`golden`), the exported graphs in
//! tract (`tract_graphs`) and the source's layering (`layers`: no import circle, `unsafe` only
//! in the FFI and the compact kernels). The tests run on parallel threads; the global allocator counts each
//! thread's allocations (tests/common/alloc.rs). `bundle::c_api` is the one test here that
//! calls the C API (and `rsmt_destroy_all`): tests that use C API handles belong in tests/c_api,
//! under its lock.

#[path = "../common"]
mod common {
    pub mod alloc;
}

mod bundle;
mod compact_weights;
mod conventions;
mod golden;
mod layers;
mod tract_graphs;
