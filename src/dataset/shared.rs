//! Built-in sequences whose frames are generated once per process and shared by every
//! run of the same scenario, while frame sharing is on ([`share_frames`]).
//!
//! A sweep runs each (sequence, mode, seed, tracker) as its own job, and each job used to
//! generate its sequence's frames again: rendering the scene, its noise and its shading,
//! most of a job's time for one tracker at N = 50. A frame is a function of (scenario,
//! frame index), so every job of a scenario can read the same frames; [`open_builtin`]
//! gives them a [`SharedSynthSequence`] over one [`FrameStore`] that keeps each frame
//! once it is generated, and hands out copies. Sharing is on only while a
//! [`FrameSharing`] guard lives (the sweep's job loop holds one): a single run reads
//! each frame once and has nothing to gain from keeping them. Memory is bounded: a
//! scenario whose frames would take more than [`STORE_BYTES`] is not kept (the
//! 2,000-frame `long-pole`), and the stores kept between runs take at most
//! [`KEPT_BYTES`] together, the least recently opened dropped first (runs still reading
//! one keep it until they end).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};

use super::synth::{SynthScenario, SynthSequence};
use super::{DatasetError, Frame, ObjectInfo, Sequence};

/// The most one scenario's kept frames may take, bytes (estimated from the image size).
pub const STORE_BYTES: usize = 256 << 20;
/// The most the stores kept between runs may take together, bytes.
pub const KEPT_BYTES: usize = 512 << 20;

/// How many [`FrameSharing`] guards live.
static SHARING: AtomicUsize = AtomicUsize::new(0);
/// The stores kept between runs, most recently opened first.
static KEPT: Mutex<VecDeque<Arc<FrameStore>>> = Mutex::new(VecDeque::new());

/// While one of these lives, [`open_builtin`] shares frames between the runs of a
/// scenario. When the last one is dropped, the kept stores are let go.
#[derive(Debug)]
#[must_use = "frames are shared only while the guard lives"]
pub struct FrameSharing(());

/// Turns frame sharing on until the guard is dropped.
pub fn share_frames() -> FrameSharing {
    SHARING.fetch_add(1, Ordering::SeqCst);
    FrameSharing(())
}

impl Drop for FrameSharing {
    fn drop(&mut self) {
        if SHARING.fetch_sub(1, Ordering::SeqCst) == 1 {
            KEPT.lock().unwrap_or_else(PoisonError::into_inner).clear();
        }
    }
}

/// One scenario's sequence and the frames generated so far (none kept when `keep` is
/// false).
#[derive(Debug)]
pub struct FrameStore {
    sequence: SynthSequence,
    frames: Vec<OnceLock<Frame>>,
}

impl FrameStore {
    fn new(sequence: SynthSequence, keep: bool) -> Self {
        let kept = if keep { sequence.len() } else { 0 };
        Self {
            frames: (0..kept).map(|_| OnceLock::new()).collect(),
            sequence,
        }
    }

    /// An estimate of the bytes of the frames of `scenario`: depth, RGB and labels.
    fn bytes(scenario: &SynthScenario) -> usize {
        let pixels = scenario.camera.width as usize * scenario.camera.height as usize;
        scenario
            .frames
            .saturating_mul(pixels.saturating_mul(4 + 3 + 2))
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
        !self.store.frames.is_empty()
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
        // Two runs asking at once may both generate it: the frames are the same.
        let frame = self.store.sequence.frame(index)?;
        Ok(cell.get_or_init(|| frame).clone())
    }
}

/// The sequence of `scenario`: with frame sharing on ([`share_frames`]), the store of an
/// earlier run of the same scenario when one is kept, else a new one, kept when its
/// frames fit [`STORE_BYTES`]; with sharing off, a store of its own that keeps nothing.
pub fn open_builtin(scenario: SynthScenario) -> Result<SharedSynthSequence, DatasetError> {
    if SHARING.load(Ordering::SeqCst) == 0 {
        let sequence = SynthSequence::new(scenario)?;
        return Ok(SharedSynthSequence {
            store: Arc::new(FrameStore::new(sequence, false)),
        });
    }
    let bytes = FrameStore::bytes(&scenario);
    let mut kept = KEPT.lock().unwrap_or_else(PoisonError::into_inner);
    let found = kept
        .iter()
        .position(|s| s.sequence.name() == scenario.name && !s.frames.is_empty());
    if let Some(store) = found.and_then(|at| kept.remove(at)) {
        kept.push_front(store.clone());
        return Ok(SharedSynthSequence { store });
    }
    // Generating the meshes under the lock keeps two runs from making the same store.
    let store = Arc::new(FrameStore::new(
        SynthSequence::new(scenario)?,
        bytes <= STORE_BYTES,
    ));
    if !store.frames.is_empty() {
        kept.push_front(store.clone());
        let mut total = 0usize;
        kept.retain(|s| {
            total = total.saturating_add(FrameStore::bytes(s.sequence.scenario()));
            total <= KEPT_BYTES
        });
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
        }
        // Off again: what was kept is let go.
        assert!(KEPT.lock().unwrap().is_empty());
    }
}
