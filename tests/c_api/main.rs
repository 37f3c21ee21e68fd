//! The C API called from Rust, one test binary: function by function (`ffi`), hostile input
//! mid-transition (`hostile_input`), retargeting (`retarget`), characters on eight threads at
//! once (`concurrency`), worker threads that end and pools that outlive models (`threads`),
//! batch jobs whose parts run on several threads against the serial batch calls (`parallel`), and
//! the ignored soak (`soak`). The registries are process-wide and the tests run on parallel
//! threads: each test holds them shared or exclusively (tests/common/capi.rs says which). The
//! global allocator counts each thread's allocations and the process's live heap bytes
//! (tests/common/alloc.rs).

#[path = "../common"]
mod common {
    pub mod alloc;
    pub mod capi;
}

mod concurrency;
mod ffi;
mod hostile_input;
mod parallel;
mod retarget;
mod soak;
mod threads;
