//! Opaque 64-bit handles and the registries behind them.
//!
//! A handle is `kind (8 bits) << 56 | generation (24 bits) << 32 | slot (32 bits)`; 0 is the null
//! handle and no live object ever has it (kinds start at 1). Objects are `Arc`s: destroying one
//! invalidates its handle at once, while users that hold a clone (a character holding its model)
//! keep it alive until they go. A slot's generation grows on every removal; a slot whose
//! generation would wrap is retired rather than reused, so a stale handle can never alias a
//! newer object.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use parking_lot::{ArcMutexGuard, Mutex, MutexGuard, RawMutex, RwLock};

use crate::error::{Error, Result};

/// A raw handle as C sees it.
pub type RawHandle = u64;

/// What a handle refers to. The numbers are part of the ABI (they are visible in handle values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum HandleKind {
    Model = 1,
    Style = 2,
    Character = 3,
    Retarget = 4,
    BatchJob = 5,
}

impl HandleKind {
    pub fn from_u8(v: u8) -> Option<HandleKind> {
        match v {
            1 => Some(HandleKind::Model),
            2 => Some(HandleKind::Style),
            3 => Some(HandleKind::Character),
            4 => Some(HandleKind::Retarget),
            5 => Some(HandleKind::BatchJob),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            HandleKind::Model => "model",
            HandleKind::Style => "style",
            HandleKind::Character => "character",
            HandleKind::Retarget => "retarget",
            HandleKind::BatchJob => "batch job",
        }
    }
}

const GEN_BITS: u32 = 24;
const GEN_MASK: u32 = (1 << GEN_BITS) - 1;
/// Generations run 1..=GEN_MAX; a slot that reaches GEN_MAX is retired when freed.
const GEN_MAX: u32 = GEN_MASK;

/// Packs a handle. `generation` must be in 1..=2^24-1.
pub fn pack(kind: HandleKind, generation: u32, slot: u32) -> RawHandle {
    ((kind as u64) << 56) | (((generation & GEN_MASK) as u64) << 32) | slot as u64
}

/// Splits a handle into (kind byte, generation, slot).
pub fn unpack(h: RawHandle) -> (u8, u32, u32) {
    ((h >> 56) as u8, ((h >> 32) as u32) & GEN_MASK, h as u32)
}

struct Slot<T> {
    generation: u32,
    value: Option<Arc<T>>,
}

struct Slots<T> {
    entries: Vec<Slot<T>>,
    free: Vec<u32>,
    live: usize,
}

/// A table of live objects of one kind, safe to use from any thread. `const`-constructible, so a
/// registry can be a `static`. For objects that change (characters) use `Registry<Guarded<T>>`.
pub struct Registry<T> {
    kind: HandleKind,
    slots: RwLock<Slots<T>>,
}

impl<T> Registry<T> {
    pub const fn new(kind: HandleKind) -> Registry<T> {
        Registry {
            kind,
            slots: RwLock::new(Slots {
                entries: Vec::new(),
                free: Vec::new(),
                live: 0,
            }),
        }
    }

    pub fn kind(&self) -> HandleKind {
        self.kind
    }

    /// Registers `value` and returns its new handle.
    pub fn insert(&self, value: T) -> Result<RawHandle> {
        self.insert_arc(Arc::new(value))
    }

    /// Registers an existing `Arc` (so the caller may keep a clone).
    pub fn insert_arc(&self, value: Arc<T>) -> Result<RawHandle> {
        let mut s = self.slots.write();
        let slot = match s.free.pop() {
            Some(i) => i,
            None => {
                let i = u32::try_from(s.entries.len()).map_err(|_| {
                    Error::InvalidArgument(format!("too many live {} objects", self.kind.name()))
                })?;
                s.entries.push(Slot {
                    generation: 1,
                    value: None,
                });
                i
            }
        };
        let e = &mut s.entries[slot as usize];
        e.value = Some(value);
        let generation = e.generation;
        s.live += 1;
        Ok(pack(self.kind, generation, slot))
    }

    fn check(&self, h: RawHandle) -> Result<(u32, u32)> {
        if h == 0 {
            return Err(Error::NullHandle(self.kind.name()));
        }
        let (kind, generation, slot) = unpack(h);
        match HandleKind::from_u8(kind) {
            Some(k) if k == self.kind => Ok((generation, slot)),
            // A live handle of another kind is the wrong kind; anything else with that kind's
            // tag (destroyed, or never issued) is stale.
            Some(k) if super::is_live_handle(h) => Err(Error::WrongHandleKind {
                expected: self.kind.name(),
                found: k.name(),
            }),
            _ => Err(Error::StaleHandle(self.kind.name())),
        }
    }

    /// Whether `h` is a live handle of this registry.
    pub fn is_live(&self, h: RawHandle) -> bool {
        self.get(h).is_ok()
    }

    /// The object behind `h`, or NullHandle / WrongHandleKind / StaleHandle.
    pub fn get(&self, h: RawHandle) -> Result<Arc<T>> {
        let (generation, slot) = self.check(h)?;
        let s = self.slots.read();
        match s.entries.get(slot as usize) {
            Some(Slot {
                generation: g,
                value: Some(v),
            }) if *g == generation => Ok(v.clone()),
            _ => Err(Error::StaleHandle(self.kind.name())),
        }
    }

    /// Unregisters `h` and returns the object (which lives on while other clones exist).
    pub fn remove(&self, h: RawHandle) -> Result<Arc<T>> {
        let (generation, slot) = self.check(h)?;
        let mut s = self.slots.write();
        let v = match s.entries.get_mut(slot as usize) {
            Some(e) if e.generation == generation && e.value.is_some() => {
                let v = e.value.take();
                let retire = e.generation >= GEN_MAX;
                if !retire {
                    e.generation += 1;
                }
                (v, retire)
            }
            _ => return Err(Error::StaleHandle(self.kind.name())),
        };
        s.live -= 1;
        if !v.1 {
            s.free.push(slot);
        }
        v.0.ok_or(Error::StaleHandle(self.kind.name()))
    }

    /// Unregisters everything; returns the objects (drop them outside any other lock).
    pub fn clear(&self) -> Vec<Arc<T>> {
        let mut s = self.slots.write();
        let mut out = Vec::with_capacity(s.live);
        let mut free = Vec::new();
        for (i, e) in s.entries.iter_mut().enumerate() {
            if let Some(v) = e.value.take() {
                out.push(v);
                if e.generation >= GEN_MAX {
                    continue; // retired
                }
                e.generation += 1;
                free.push(i as u32);
            }
        }
        s.free.extend(free);
        s.live = 0;
        out
    }

    /// Live objects.
    pub fn len(&self) -> usize {
        self.slots.read().live
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every live handle, in slot order.
    pub fn handles(&self) -> Vec<RawHandle> {
        let s = self.slots.read();
        s.entries
            .iter()
            .enumerate()
            .filter(|(_, e)| e.value.is_some())
            .map(|(i, e)| pack(self.kind, e.generation, i as u32))
            .collect()
    }

    #[cfg(test)]
    fn set_generation_for_test(&self, slot: u32, generation: u32) {
        self.slots.write().entries[slot as usize].generation = generation;
    }
}

/// A mutable object behind a handle: a mutex plus a poison flag. A panic while the lock is held
/// (caught at the C boundary) poisons the object: later locks return `Error::Poisoned`, so a
/// half-updated object is never used again; the user can only destroy it.
pub struct Guarded<T> {
    what: &'static str,
    poisoned: AtomicBool,
    /// In an `Arc` of its own so that a lock can own it ([`Guarded::try_lock_owned`]).
    inner: Arc<Mutex<T>>,
}

/// The lock guard of a [`Guarded`]; dereferences to `T`.
pub struct GuardedLock<'a, T> {
    poisoned: &'a AtomicBool,
    guard: MutexGuard<'a, T>,
}

impl<T> Guarded<T> {
    /// `what` names the object in error messages ("character").
    pub fn new(what: &'static str, value: T) -> Guarded<T> {
        Guarded {
            what,
            poisoned: AtomicBool::new(false),
            inner: Arc::new(Mutex::new(value)),
        }
    }

    fn poisoned_err(&self) -> Error {
        Error::Poisoned(format!(
            "this {} was left inconsistent by an internal panic; destroy it",
            self.what
        ))
    }

    /// Locks, waiting for another thread if needed.
    pub fn lock(&self) -> Result<GuardedLock<'_, T>> {
        if self.poisoned.load(Ordering::Acquire) {
            return Err(self.poisoned_err());
        }
        let guard = self.inner.lock();
        Ok(GuardedLock {
            poisoned: &self.poisoned,
            guard,
        })
    }

    /// Locks without waiting: `Error::Busy` if another thread holds it (a threading-contract
    /// violation to report rather than to serialise silently).
    pub fn try_lock(&self) -> Result<GuardedLock<'_, T>> {
        if self.poisoned.load(Ordering::Acquire) {
            return Err(self.poisoned_err());
        }
        match self.inner.try_lock() {
            Some(guard) => Ok(GuardedLock {
                poisoned: &self.poisoned,
                guard,
            }),
            None => Err(Error::Busy(format!(
                "this {} is in use on another thread",
                self.what
            ))),
        }
    }

    pub fn is_poisoned(&self) -> bool {
        self.poisoned.load(Ordering::Acquire)
    }

    /// [`Guarded::try_lock`] for a lock held across calls (a batch job's, from prepare to
    /// finish): it owns a reference to the object and may be released on another thread.
    pub fn try_lock_owned(self: &Arc<Self>) -> Result<OwnedLock<T>> {
        if self.is_poisoned() {
            return Err(self.poisoned_err());
        }
        match self.inner.try_lock_arc() {
            Some(guard) => Ok(OwnedLock {
                owner: Arc::clone(self),
                guard,
            }),
            None => Err(Error::Busy(format!(
                "this {} is in use on another thread",
                self.what
            ))),
        }
    }
}

/// A lock of a [`Guarded`] that owns the object's reference ([`Guarded::try_lock_owned`]).
/// Dropped during a panic, or [`OwnedLock::poison`]ed, it poisons the object.
pub struct OwnedLock<T> {
    owner: Arc<Guarded<T>>,
    guard: ArcMutexGuard<RawMutex, T>,
}

impl<T> OwnedLock<T> {
    /// Whether this is a lock of `other`.
    pub fn locks(&self, other: &Arc<Guarded<T>>) -> bool {
        Arc::ptr_eq(&self.owner, other)
    }

    /// Marks the object unusable: a panic left it half-updated.
    pub fn poison(&self) {
        self.owner.poisoned.store(true, Ordering::Release);
    }
}

impl<T> std::ops::Deref for OwnedLock<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.guard
    }
}

impl<T> std::ops::DerefMut for OwnedLock<T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.guard
    }
}

impl<T> Drop for OwnedLock<T> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.poison();
        }
    }
}

impl<T> std::ops::Deref for GuardedLock<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.guard
    }
}

impl<T> std::ops::DerefMut for GuardedLock<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.guard
    }
}

impl<T> Drop for GuardedLock<'_, T> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.poisoned.store(true, Ordering::Release);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn handle_layout() {
        let h = pack(HandleKind::Style, 5, 7);
        assert_eq!(h, (2u64 << 56) | (5u64 << 32) | 7);
        assert_eq!(unpack(h), (2, 5, 7));
        assert_eq!(
            unpack(pack(HandleKind::Model, GEN_MAX, u32::MAX)),
            (1, GEN_MAX, u32::MAX)
        );
    }

    #[test]
    fn insert_get_remove() {
        let r: Registry<String> = Registry::new(HandleKind::Model);
        let a = r.insert("a".into()).unwrap();
        let b = r.insert("b".into()).unwrap();
        assert_ne!(a, 0);
        assert_ne!(a, b);
        assert_eq!(*r.get(a).unwrap(), "a");
        assert_eq!(r.len(), 2);
        let kept = r.get(a).unwrap();
        assert_eq!(*r.remove(a).unwrap(), "a");
        // Destroyed: the handle is stale at once, but a holder's clone lives on.
        assert_eq!(r.get(a).unwrap_err(), Error::StaleHandle("model"));
        assert_eq!(r.remove(a).unwrap_err(), Error::StaleHandle("model"));
        assert_eq!(*kept, "a");
        // The slot is reused with a new generation; the old handle stays stale.
        let c = r.insert("c".into()).unwrap();
        assert_eq!(unpack(c).2, unpack(a).2);
        assert_ne!(c, a);
        assert_eq!(r.get(a).unwrap_err(), Error::StaleHandle("model"));
        assert_eq!(*r.get(c).unwrap(), "c");
        assert_eq!(r.handles(), vec![c, b]);
    }

    #[test]
    fn null_wrong_kind_and_foreign() {
        let r: Registry<u32> = Registry::new(HandleKind::Model);
        let h = r.insert(1).unwrap();
        assert_eq!(r.get(0).unwrap_err(), Error::NullHandle("model"));
        let (_, g, s) = unpack(h);
        // A style-kind value that no live style has is stale (the wrong kind needs a live one,
        // tests/core/bundle.rs).
        let as_style = pack(HandleKind::Style, g, s);
        assert_eq!(r.get(as_style).unwrap_err(), Error::StaleHandle("model"));
        // Foreign values: unknown kind, slot out of range, generation never issued.
        assert_eq!(r.get(0xDEAD_BEEF).unwrap_err(), Error::StaleHandle("model"));
        assert_eq!(
            r.get(pack(HandleKind::Model, 1, 999)).unwrap_err(),
            Error::StaleHandle("model")
        );
        assert_eq!(
            r.get(pack(HandleKind::Model, g + 1, s)).unwrap_err(),
            Error::StaleHandle("model")
        );
        assert_eq!(r.get(u64::MAX).unwrap_err(), Error::StaleHandle("model"));
    }

    #[test]
    fn generation_wrap_retires_the_slot() {
        let r: Registry<u32> = Registry::new(HandleKind::Character);
        let h = r.insert(1).unwrap();
        let slot = unpack(h).2;
        r.remove(h).unwrap();
        // Pretend the slot has been reused 2^24 - 2 times.
        r.set_generation_for_test(slot, GEN_MAX);
        let last = r.insert(2).unwrap();
        assert_eq!(unpack(last), (3, GEN_MAX, slot));
        r.remove(last).unwrap();
        // Never reused: a new object gets a new slot, and no handle with generation 0 exists.
        let next = r.insert(3).unwrap();
        assert_ne!(unpack(next).2, slot);
        assert_eq!(r.get(last).unwrap_err(), Error::StaleHandle("character"));
        assert_eq!(
            r.get(pack(HandleKind::Character, 0, slot)).unwrap_err(),
            Error::StaleHandle("character")
        );
    }

    #[test]
    fn clear_invalidates_everything() {
        let r: Registry<u32> = Registry::new(HandleKind::Style);
        let hs: Vec<_> = (0..5).map(|i| r.insert(i).unwrap()).collect();
        let gone = r.clear();
        assert_eq!(gone.len(), 5);
        assert!(r.is_empty());
        for h in hs {
            assert_eq!(r.get(h).unwrap_err(), Error::StaleHandle("style"));
        }
        let h = r.insert(9).unwrap();
        assert_eq!(*r.get(h).unwrap(), 9);
    }

    #[test]
    fn concurrent_use() {
        let r: Arc<Registry<u64>> = Arc::new(Registry::new(HandleKind::Model));
        let threads: Vec<_> = (0..4)
            .map(|t| {
                let r = r.clone();
                std::thread::spawn(move || {
                    for i in 0..500u64 {
                        let h = r.insert(t * 1000 + i).unwrap();
                        assert_eq!(*r.get(h).unwrap(), t * 1000 + i);
                        r.remove(h).unwrap();
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert!(r.is_empty());
    }

    #[test]
    fn guarded_poisons_on_panic_and_reports_busy() {
        let g = Arc::new(Guarded::new("character", 0u32));
        *g.lock().unwrap() += 1;
        {
            let _held = g.lock().unwrap();
            let g2 = g.clone();
            let busy = std::thread::spawn(move || g2.try_lock().err())
                .join()
                .unwrap();
            assert!(matches!(busy, Some(Error::Busy(_))));
        }
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let mut l = g.lock().unwrap();
            *l += 1;
            panic!("mid-update");
        }));
        assert!(r.is_err());
        assert!(g.is_poisoned());
        assert!(matches!(g.lock().err(), Some(Error::Poisoned(_))));
    }
}
