//! Built-in synthetic sequences (`builtin:NAME`) whose frames are generated once per
//! process and shared by every run of the same scenario, while frame sharing is on
//! ([`share_frames`]).
//!
//! A sweep runs each (sequence, mode, seed, tracker) as its own job, and each job used to
//! generate its sequence's frames again: rendering the scene, its noise and its shading,
//! most of a job's time for one tracker at N = 50. A frame is a function of (scenario,
//! frame index), so the jobs of a scenario can read the same frames: they get a
//! [`SharedSynthSequence`] over one store that keeps each frame once it is generated and
//! hands out copies. Sharing is on only while a [`FrameSharing`] guard lives (the sweep's
//! job loop holds one): a single run reads each frame once and has nothing to gain from
//! keeping them.
//!
//! Memory is bounded. A scenario whose frames would take more than [`STORE_BYTES`] is
//! never kept (the 2,000-frame `long-pole`). The stores that keep frames take at most
//! [`LIVE_BYTES`] together, counting those still read by a run: past that, a new run of
//! another scenario gets a store that keeps nothing (it generates its frames as before).
//! Between runs, the most recently opened stores are kept up to [`KEPT_BYTES`], so that
//! the next job of a scenario finds its frames; a store let go is generated again by the
//! next run that needs it. Two runs asking for the same new frame at once may both
//! generate it; the frames are the same.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock, PoisonError, Weak};

use super::synth::{SynthScenario, SynthSequence};
use super::{DatasetError, Frame, ObjectInfo, Sequence};

/// The most one scenario's kept frames may take, bytes (estimated from the image size).
pub const STORE_BYTES: usize = 256 << 20;
/// The most the stores that keep frames may take together, those in use included, bytes.
pub const LIVE_BYTES: usize = 768 << 20;
/// The most the stores kept between runs may take together, bytes.
pub const KEPT_BYTES: usize = 512 << 20;

/// The guards, the stores that keep frames, and those kept between runs, under one lock.
struct Registry {
    guards: usize,
    live: Vec<Weak<FrameStore>>,
    kept: VecDeque<Arc<FrameStore>>,
}

static REGISTRY: Mutex<Registry> = Mutex::new(Registry {
    guards: 0,
    live: Vec::new(),
    kept: VecDeque::new(),
});

fn registry() -> MutexGuard<'static, Registry> {
    REGISTRY.lock().unwrap_or_else(PoisonError::into_inner)
}

/// While one of these lives, built-in sequences share their frames between the runs of
/// a scenario. When the last one is dropped, the stores kept between runs are let go.
#[derive(Debug)]
#[must_use = "frames are shared only while the guard lives"]
pub struct FrameSharing(());

/// Turns frame sharing on until the guard is dropped.
pub fn share_frames() -> FrameSharing {
    registry().guards += 1;
    FrameSharing(())
}

impl Drop for FrameSharing {
    fn drop(&mut self) {
        let mut r = registry();
        r.guards = r.guards.saturating_sub(1);
        if r.guards == 0 {
            r.kept.clear();
        }
    }
}

/// One scenario's sequence and the frames generated so far (none kept when `frames` is
/// empty).
struct FrameStore {
    sequence: SynthSequence,
    frames: Vec<OnceLock<Frame>>,
    bytes: usize,
}

impl std::fmt::Debug for FrameStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameStore")
            .field("sequence", &self.sequence)
            .field("keeps_frames", &!self.frames.is_empty())
            .finish()
    }
}

impl FrameStore {
    fn new(sequence: SynthSequence, keep: bool) -> Self {
        let bytes = Self::bytes(sequence.scenario());
        let kept = if keep { sequence.len() } else { 0 };
        Self {
            frames: (0..kept).map(|_| OnceLock::new()).collect(),
            sequence,
            bytes,
        }
    }

    /// An estimate of the bytes of the frames of `scenario`: depth, RGB and labels.
    fn bytes(scenario: &SynthScenario) -> usize {
        let pixels = scenario.camera.width as usize * scenario.camera.height as usize;
        scenario
            .frames
            .saturating_mul(pixels.saturating_mul(4 + 3 + 2))
    }

    fn keeps_frames(&self) -> bool {
        !self.frames.is_empty()
    }
}

/// A built-in sequence that reads its frames from a store it may share with other runs
/// of the same scenario (see the module's documentation). Its frames are those of
/// [`SynthSequence`], bit for bit.
#[derive(Debug, Clone)]
pub struct SharedSynthSequence {
    store: Arc<FrameStore>,
}

impl SharedSynthSequence {
    /// The generator underneath (its scenario and meshes).
    pub fn sequence(&self) -> &SynthSequence {
        &self.store.sequence
    }

    /// True when its frames are kept (shared with other runs of its scenario).
    pub fn keeps_frames(&self) -> bool {
        self.store.keeps_frames()
    }
}

impl Sequence for SharedSynthSequence {
    fn name(&self) -> &str {
        self.store.sequence.name()
    }

    fn len(&self) -> usize {
        self.store.sequence.len()
    }

    fn objects(&self) -> &[ObjectInfo] {
        self.store.sequence.objects()
    }

    fn frame(&self, index: usize) -> Result<Frame, DatasetError> {
        let Some(cell) = self.store.frames.get(index) else {
            return self.store.sequence.frame(index);
        };
        if let Some(frame) = cell.get() {
            return Ok(frame.clone());
        }
        let frame = self.store.sequence.frame(index)?;
        Ok(cell.get_or_init(|| frame).clone())
    }
}

impl Registry {
    /// Keeps `store` between runs, the most recent first, within [`KEPT_BYTES`].
    fn keep(&mut self, store: &Arc<FrameStore>) {
        self.kept.retain(|s| !Arc::ptr_eq(s, store));
        self.kept.push_front(store.clone());
        let mut total = 0usize;
        self.kept.retain(|s| {
            total = total.saturating_add(s.bytes);
            total <= KEPT_BYTES
        });
    }
}

/// The sequence of `scenario`, which must be [`SynthScenario::named`] of its own name
/// (stores are found by name). With frame sharing on ([`share_frames`]): the store of
/// the scenario when one keeps frames, else a new one, which keeps frames when they fit
/// [`STORE_BYTES`] and [`LIVE_BYTES`]. With sharing off: a store of its own that keeps
/// nothing.
pub(crate) fn open_builtin(scenario: SynthScenario) -> Result<SharedSynthSequence, DatasetError> {
    let mut r = registry();
    if r.guards == 0 {
        drop(r);
        let sequence = SynthSequence::new(scenario)?;
        return Ok(SharedSynthSequence {
            store: Arc::new(FrameStore::new(sequence, false)),
        });
    }
    let live: Vec<Arc<FrameStore>> = r.live.iter().filter_map(Weak::upgrade).collect();
    r.live.retain(|w| w.strong_count() > 0);
    if let Some(store) = live.iter().find(|s| s.sequence.name() == scenario.name) {
        r.keep(store);
        return Ok(SharedSynthSequence {
            store: store.clone(),
        });
    }
    let in_use: usize = live.iter().map(|s| s.bytes).sum();
    let bytes = FrameStore::bytes(&scenario);
    let keep = bytes <= STORE_BYTES && in_use.saturating_add(bytes) <= LIVE_BYTES;
    // Made under the lock (the meshes only; frames are generated outside it), so that
    // two runs opening the same scenario get one store.
    let store = Arc::new(FrameStore::new(SynthSequence::new(scenario)?, keep));
    if keep {
        r.live.push(Arc::downgrade(&store));
        r.keep(&store);
    }
    Ok(SharedSynthSequence { store })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a failed expectation is the failure

    use super::*;

    fn named(name: &str) -> SynthScenario {
        SynthScenario::named(name).unwrap()
    }

    /// One test, since sharing is a switch for the whole process.
    #[test]
    fn runs_of_a_scenario_share_its_frames_while_sharing_is_on() {
        let fresh = SynthSequence::new(named("occluded-mug")).unwrap();
        // Off: a store of its own that keeps nothing.
        let alone = open_builtin(named("occluded-mug")).unwrap();
        assert!(!alone.keeps_frames());
        assert_eq!(alone.frame(3).unwrap(), fresh.frame(3).unwrap());
        {
            let _sharing = share_frames();
            let a = open_builtin(named("occluded-mug")).unwrap();
            let b = open_builtin(named("occluded-mug")).unwrap();
            assert!(a.keeps_frames());
            assert!(Arc::ptr_eq(&a.store, &b.store));
            // Kept once generated, and the same as the generator's, bit for bit.
            for index in [0, 5, 5, 59] {
                assert_eq!(a.frame(index).unwrap(), fresh.frame(index).unwrap());
            }
            assert!(b.store.frames[5].get().is_some());
            assert!(b.store.frames[6].get().is_none());
            assert_eq!(b.frame(5).unwrap(), fresh.frame(5).unwrap());
            // Past the end: the generator's error.
            assert!(a.frame(60).is_err());
            // Another scenario has a store of its own; a long one keeps nothing.
            let c = open_builtin(named("can-pole")).unwrap();
            assert!(c.keeps_frames() && !Arc::ptr_eq(&a.store, &c.store));
            assert!(FrameStore::bytes(&named("long-pole")) > STORE_BYTES);
            assert!(!open_builtin(named("long-pole")).unwrap().keeps_frames());
            // Dropped and opened again while sharing: the kept store.
            let kept = Arc::downgrade(&a.store);
            drop((a, b));
            let again = open_builtin(named("occluded-mug")).unwrap();
            assert!(Arc::ptr_eq(&kept.upgrade().unwrap(), &again.store));
            // The stores that keep frames stay within LIVE_BYTES, those in use counted
            // (nothing is generated here: a store's frames are made when read).
            let per_store = FrameStore::bytes(&named("bench-00"));
            let open: Vec<SharedSynthSequence> = (0..8)
                .map(|i| open_builtin(named(&format!("bench-{i:02}"))).unwrap())
                .collect();
            let keeping = open.iter().filter(|s| s.keeps_frames()).count();
            // occluded-mug and can-pole are in use too.
            assert_eq!(
                keeping,
                LIVE_BYTES / per_store - 2,
                "{per_store} bytes a store"
            );
            assert!(
                open.iter()
                    .rev()
                    .take(8 - keeping)
                    .all(|s| !s.keeps_frames())
            );
            drop(open);
        }
        // Off again: what was kept is let go.
        assert!(registry().kept.is_empty());
    }
}
