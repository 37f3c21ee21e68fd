//! `RsmtWorld`: the engine singleton that owns every character and steps them in one batch.

use godot::prelude::*;

use crate::world::{FrameGate, World};

/// Steps every `RsmtCharacter` of the scene together, once per frame: the first character
/// whose skeleton modifier runs in a frame ticks the world by that frame's delta, which steps
/// the model frames due for all characters in one batched run per model (see
/// `rsmt-godot`'s `world` module); the others read their poses. Available in GDScript as the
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
        match self.core.tick(delta as f32) {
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

impl RsmtWorld {
    /// Ticks by `delta` unless this frame (a physics frame when `physics`) was ticked already.
    pub(crate) fn tick_frame(&mut self, physics: bool, frame: u64, delta: f64) {
        if self.gate.first(physics, frame) {
            self.tick(delta);
        }
    }
}
