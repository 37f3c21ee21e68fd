//! Native programs and engine packages against the library, one test binary: the C harness and
//! sample (`c_harness`), the committed header (`header`), the C++ and C# bindings
//! (`cpp_binding`, `csharp_binding`), the engine samples' staging scripts (`engine_staging`) and
//! the Unity and Unreal packages' layouts (`unity_package`, `unreal_plugin`). What calls the
//! library runs in a process of its own (built with the `cc` crate, g++ or mcs), and each test
//! writes its own files under CARGO_TARGET_TMPDIR, so the tests run on parallel threads; this
//! binary does not link the runtime itself.

#[path = "../common"]
mod common {
    pub mod native;
}

mod c_harness;
mod cpp_binding;
mod csharp_binding;
mod engine_staging;
mod header;
mod unity_package;
mod unreal_plugin;
