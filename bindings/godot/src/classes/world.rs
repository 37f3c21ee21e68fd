//! `RsmtWorld`: the engine singleton that owns every character and steps them in one batch, its
//! parts on Godot's `WorkerThreadPool` (a group task) or on the main thread.

use std::fmt;
use std::hash::{Hash, Hasher};
use std::sync::Arc;

use godot::builtin::RustCallable;
use godot::classes::WorkerThreadPool;
use godot::prelude::*;
use rsmt::character::Character;
use rsmt::job::BatchJob;

use crate::world::{FrameGate, World};

/// The callable of the world's group task: element `i` runs part `i` of the batch job (on a
/// worker thread; it reads only the job, which is made for that).
struct RunPart {
    job: Arc<BatchJob<Character>>,
}

impl PartialEq for RunPart {
    fn eq(&self, other: &RunPart) -> bool {
        Arc::ptr_eq(&self.job, &other.job)
    }
}

impl Hash for RunPart {
    fn hash<H: Hasher>(&self, state: &mut H) {
        Arc::as_ptr(&self.job).hash(state);
    }
}

impl fmt::Display for RunPart {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("rsmt_run_job_part")
    }
}

impl RustCallable for RunPart {
    fn invoke(&mut self, args: &[&Variant]) -> Variant {
        if let Some(i) = args.first().and_then(|v| v.try_to::<i64>().ok()) {
            // A part's failure is its characters', which the tick reports.
            let _ = self.job.run_part(i as usize);
        }
        Variant::nil()
    }
}

/// Steps every `RsmtCharacter` of the scene together, once per frame: the first character
/// whose skeleton modifier runs in a frame ticks the world by that frame's delta, which steps
/// the model frames due for all characters in one batch (see `rsmt-godot`'s `world` module):
/// with `parallel` (the default) its parts run on Godot's `WorkerThreadPool` as one group task,
/// which the tick waits for; otherwise on the main thread. The poses are the same to the bit.
/// The other characters read their poses. Available in GDScript as the
/// global `RsmtWorld`. Main thread only: every character borrows this one object, so
/// characters refuse to run from a sub-thread process group (an error says so) rather than
/// borrow it from two threads at once.
#[derive(GodotClass)]
#[class(init, singleton)]
pub struct RsmtWorld {
    pub(crate) core: World,
    /// The engine frame of the last tick.
    gate: FrameGate,
    ticks: u64,
    last_error: GString,
    /// Run the batch's parts on the `WorkerThreadPool` (true, the default) or on the main
    /// thread.
    #[var]
    #[init(val = true)]
    parallel: bool,
    /// The group task's callable, made once.
    run_part: Option<Callable>,
    base: Base<Object>,
}

#[godot_api]
impl RsmtWorld {
    /// Number of characters in the world.
    #[func]
    fn get_character_count(&self) -> i64 {
        self.core.len() as i64
    }
    /// How many times the world has been ticked.
    #[func]
    fn get_tick_count(&self) -> i64 {
        self.ticks as i64
    }
    /// The message of the last failed tick, empty after a good one.
    #[func]
    fn get_last_error(&self) -> GString {
        self.last_error.clone()
    }
    /// Ticks the world by `delta` seconds now, outside the automatic once-per-frame tick (for
    /// a custom clock, tests, or offline capture); false, with the error printed, on failure.
    #[func]
    fn tick(&mut self, delta: f64) -> bool {
        self.ticks += 1;
        let r = if self.parallel {
            let run_part = &mut self.run_part;
            self.core.tick_with(delta as f32, |parts, job| {
                let call = run_part.get_or_insert_with(|| {
                    Callable::from_custom(RunPart {
                        job: Arc::clone(job),
                    })
                });
                run_group(call, parts);
            })
        } else {
            self.core.tick(delta as f32)
        };
        match r {
            Ok(()) => {
                self.last_error = GString::new();
                true
            }
            Err(e) => {
                let msg = format!("RsmtWorld: {e}");
                godot_error!("{msg}");
                self.last_error = GString::from(msg.as_str());
                false
            }
        }
    }
}

/// Runs `call` for elements `0..parts` as one `WorkerThreadPool` group task and waits for it.
fn run_group(call: &Callable, parts: usize) {
    if parts == 0 {
        return;
    }
    let mut pool = WorkerThreadPool::singleton();
    let task = pool
        .add_group_task_ex(call, parts as i32)
        .description("rsmt batch parts")
        .done();
    pool.wait_for_group_task_completion(task);
}

impl RsmtWorld {
    /// Ticks by `delta` unless this frame (a physics frame when `physics`) was ticked already.
    pub(crate) fn tick_frame(&mut self, physics: bool, frame: u64, delta: f64) {
        if self.gate.first(physics, frame) {
            self.tick(delta);
        }
    }
}
