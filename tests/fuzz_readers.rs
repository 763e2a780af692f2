//! Property-based fuzzing of every file reader and the TOML tracker config: PNG colour,
//! depth and label images, MATLAB 5 `-meta.mat`, YCB-Video `-box.txt` and `points.xyz`,
//! PLY, OBJ, STL, glTF/GLB, NPY, the BOP scene JSON files, the LUMBER layout and
//! `TrackerConfig`. Each reader gets (a) arbitrary bytes, (b) mutations of a small valid
//! file (bit flips, truncation, inserted bytes, numbers swapped for huge or odd ones),
//! (c) structured inputs whose headers claim huge sizes (a PLY `element vertex
//! 4294967295`, a MAT dimension of 2^31, an NPY shape of 65536 × 65536, a glTF count of
//! 2^62, node cycles, `/dev/zero` as a buffer, ...) and, where a file holds poses or
//! parameters, (d) well-formed files of odd values (shears of determinant 1, values past
//! `f32`, NaN), which must be rejected exactly when a value is unusable.
//!
//! Each case must return `Ok` or `Err` without panicking, and its peak heap use must stay
//! within a bound proportional to the input's length (a counting global allocator
//! measures it per thread): a header that claims 2^32 vertices must be an error before
//! anything that size is allocated. An allocation past 768 MiB fails outright, which
//! aborts the binary after printing the reader and its input (proptest cannot report an
//! abort). `Ok` results are checked for what their reader promises (sizes that agree,
//! finite unit rotations, valid configs that survive `to_toml`).
//!
//! Deterministic: 256 cases per property from a fixed RNG seed, no failure-persistence
//! files, scratch files under the temp folder removed after each case. The regression
//! tests at the end pin the inputs the fuzzing found, each with what it used to do.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure

use std::f64::consts::FRAC_1_SQRT_2;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use beliefscope::TrackerConfig;
use beliefscope::dataset::Sequence;
use beliefscope::dataset::bop::{BopScene, read_models_info};
use beliefscope::dataset::lumber::{LumberSequence, read_npy_u8, write_npy_u8};
use beliefscope::dataset::mat::{MatVariable, write_mat};
use beliefscope::dataset::ycb::{read_boxes, read_meta};
use beliefscope::dataset::{
    RgbImage, load_depth_png, load_label_png, load_rgb_png, write_rgb_png, write_u8_png,
    write_u16_png,
};
use beliefscope::geometry::{PinholeCamera, Pose};
use beliefscope::mesh::{
    TriangleMesh, load_gltf, load_mesh, load_obj, load_ply, load_stl, load_xyz, write_obj,
    write_ply, write_stl,
};
use glam::Vec3;
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngSeed, TestCaseError};

// ---------------------------------------------------------------------------------------
// Heap accounting: a global allocator that counts each thread's live bytes, so that a case
// can measure its own peak (tests run on parallel threads, each with its own counters).

mod counting {
    #![allow(unsafe_code)] // test only: a counting wrapper that forwards to `System`

    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    /// The test binary's allocator.
    pub struct Counting;

    thread_local! {
        static LIVE: Cell<usize> = const { Cell::new(0) };
        static PEAK: Cell<usize> = const { Cell::new(0) };
        /// While measuring: the live bytes at the start and the most a case may add.
        static WINDOW: Cell<Option<(usize, usize)>> = const { Cell::new(None) };
        /// The reader being measured, and the input it reads (a slice's start and length).
        static WHAT: Cell<&'static str> = const { Cell::new("") };
        static INPUT: Cell<(*const u8, usize)> = const { Cell::new((std::ptr::null(), 0)) };
    }

    /// Says on stderr which reader asked for `n` bytes past the cap, and on what input:
    /// the allocation fails and aborts the test binary, so proptest cannot report it.
    /// Formats on the stack: nothing here may allocate much.
    fn report(n: usize) {
        struct Line {
            bytes: [u8; 4096],
            len: usize,
        }
        impl std::fmt::Write for Line {
            fn write_str(&mut self, s: &str) -> std::fmt::Result {
                let k = s.len().min(self.bytes.len() - self.len);
                self.bytes[self.len..self.len + k].copy_from_slice(&s.as_bytes()[..k]);
                self.len += k;
                Ok(())
            }
        }
        use std::fmt::Write as _;
        let mut line = Line {
            bytes: [0; 4096],
            len: 0,
        };
        let what = WHAT.try_with(Cell::get).unwrap_or("");
        let _ = write!(
            line,
            "\nfuzz_readers: {what} asked for {n} bytes past the cap"
        );
        let (ptr, len) = INPUT.try_with(Cell::get).unwrap_or((std::ptr::null(), 0));
        if !ptr.is_null() {
            // SAFETY: `with_input` set these from a slice that outlives the call it wraps,
            // and clears them when that call returns.
            let input = unsafe { std::slice::from_raw_parts(ptr, len) };
            let _ = write!(line, ", reading {len} bytes: b\"{}\"", input.escape_ascii());
        }
        let _ = line.write_str("\n");
        let _ = std::io::Write::write_all(&mut std::io::stderr(), &line.bytes[..line.len]);
    }

    /// Counts `n` more bytes; false (and nothing counted) when a measured case would pass
    /// its hard cap, so that the allocation fails instead of taking the machine's memory.
    fn grow(n: usize) -> bool {
        LIVE.try_with(|live| {
            let now = live.get().wrapping_add(n);
            if let Some((start, cap)) = WINDOW.try_with(Cell::get).ok().flatten()
                && now.wrapping_sub(start) > cap
            {
                report(n);
                return false;
            }
            live.set(now);
            let _ = PEAK.try_with(|p| p.set(p.get().max(now)));
            true
        })
        .unwrap_or(true)
    }

    fn shrink(n: usize) {
        let _ = LIVE.try_with(|live| live.set(live.get().wrapping_sub(n)));
    }

    // SAFETY: every method forwards to `System` with the caller's arguments; the counters
    // are const-initialised thread-locals without destructors, which never allocate.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            if !grow(layout.size()) {
                return std::ptr::null_mut();
            }
            // SAFETY: as the caller promised for `layout`.
            let p = unsafe { System.alloc(layout) };
            if p.is_null() {
                shrink(layout.size());
            }
            p
        }

        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            if !grow(layout.size()) {
                return std::ptr::null_mut();
            }
            // SAFETY: as the caller promised for `layout`.
            let p = unsafe { System.alloc_zeroed(layout) };
            if p.is_null() {
                shrink(layout.size());
            }
            p
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            shrink(layout.size());
            // SAFETY: `ptr` came from this allocator (so from `System`) with `layout`.
            unsafe { System.dealloc(ptr, layout) }
        }

        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            let old = layout.size();
            if new_size > old && !grow(new_size - old) {
                return std::ptr::null_mut();
            }
            // SAFETY: as the caller promised for `ptr`, `layout` and `new_size`.
            let p = unsafe { System.realloc(ptr, layout, new_size) };
            if p.is_null() {
                if new_size > old {
                    shrink(new_size - old);
                }
            } else if new_size < old {
                shrink(old - new_size);
            }
            p
        }
    }

    /// Runs `f` and returns its result with the most bytes it had allocated at once. An
    /// allocation past `cap` bytes fails (and aborts the test binary, naming `what`).
    pub fn measure<T>(what: &'static str, cap: usize, f: impl FnOnce() -> T) -> (T, usize) {
        struct Reset;
        impl Drop for Reset {
            fn drop(&mut self) {
                WINDOW.with(|w| w.set(None));
            }
        }
        WHAT.with(|w| w.set(what));
        let start = LIVE.with(Cell::get);
        PEAK.with(|p| p.set(start));
        WINDOW.with(|w| w.set(Some((start, cap))));
        let reset = Reset;
        let out = f();
        drop(reset);
        let peak = PEAK.with(Cell::get).wrapping_sub(start);
        (out, peak)
    }

    /// Runs `f` with `input` as the input that a refused allocation is reported with.
    pub fn with_input<T>(input: &[u8], f: impl FnOnce() -> T) -> T {
        struct Reset;
        impl Drop for Reset {
            fn drop(&mut self) {
                INPUT.with(|i| i.set((std::ptr::null(), 0)));
            }
        }
        INPUT.with(|i| i.set((input.as_ptr(), input.len())));
        let _reset = Reset;
        f()
    }
}

#[global_allocator]
static ALLOCATOR: counting::Counting = counting::Counting;

/// Heap any reader may use whatever its input (buffers, decoder state, error messages).
const BASE_BYTES: usize = 2 << 20;
/// A case that allocates this much has lost all bound: the allocation fails.
const HARD_CAP_BYTES: usize = 768 << 20;
/// Bytes of heap per byte of input for most readers (decoded values are at most a few
/// times larger than their text or binary form, and vectors double as they grow).
const PER_BYTE: usize = 64;
/// For PNG: deflate expands at most 1032:1, palette expansion to RGBA 32:1, and the
/// decoded buffer is converted once more.
const PNG_PER_BYTE: usize = 1032 * 32 * 3;
/// For MAT: deflate's 1032:1 again, and one-byte values become 8-byte `f64`s.
const MAT_PER_BYTE: usize = 1032 * 8 + PER_BYTE;

/// Runs a reader on an input of `len` bytes and fails the case when its peak heap use
/// passes `per_byte × len + BASE_BYTES`.
fn bounded<T>(
    what: &'static str,
    len: usize,
    per_byte: usize,
    f: impl FnOnce() -> T,
) -> Result<T, TestCaseError> {
    let (out, peak) = counting::measure(what, HARD_CAP_BYTES, f);
    let bound = per_byte * len + BASE_BYTES;
    prop_assert!(
        peak <= bound,
        "{what}: {peak} bytes of heap for {len} bytes of input (bound {bound})"
    );
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Configuration, scratch files and mutations.

/// The runner: `cases` cases from a fixed seed, no persistence files.
fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x00be_11ef_5c0e),
        failure_persistence: None,
        max_shrink_iters: 4096,
        ..Config::default()
    }
}

/// A fresh path under the temp folder, unique in this process.
fn scratch_path(tag: &str, ext: &str) -> PathBuf {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    std::env::temp_dir().join(format!(
        "beliefscope-fuzz-{}-{tag}-{}.{ext}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ))
}

/// A scratch file or folder, removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        if self.0.is_dir() {
            let _ = std::fs::remove_dir_all(&self.0);
        } else {
            let _ = std::fs::remove_file(&self.0);
        }
    }
}

/// Writes `bytes` to a scratch file named `*.{ext}` and runs `f` on its path.
fn with_file<T>(ext: &str, bytes: &[u8], f: impl FnOnce(&Path) -> T) -> T {
    let file = Scratch(scratch_path("file", ext));
    std::fs::write(&file.0, bytes).unwrap();
    counting::with_input(bytes, || f(&file.0))
}

/// The bytes a writer puts in a scratch file.
fn written(ext: &str, write: impl FnOnce(&Path)) -> Vec<u8> {
    let file = Scratch(scratch_path("seed", ext));
    write(&file.0);
    std::fs::read(&file.0).unwrap()
}

/// Numbers and punctuation that readers trip on, as text.
const ODD_TEXT: &[&str] = &[
    "0",
    "-1",
    "-0",
    "1",
    "3",
    "255",
    "65536",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "18446744073709551615",
    "99999999999999999999999999",
    "1e308",
    "-1e308",
    "1e39",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "0.5",
    " ",
    "\n",
    "\"",
    ",",
    "[",
    "]",
    "{",
    "}",
    ":",
    "(",
    ")",
    "null",
];

/// Numbers that are valid where numbers are (in JSON, TOML, PLY and OBJ text) but odd
/// as values: zero, negative, huge, tiny, past `f32`, past integer types.
const ODD_NUMBERS: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1",
    "2",
    "0.5",
    "-0.5",
    "1e-45",
    "1e39",
    "-1e39",
    "1e308",
    "65536",
    "4294967295",
    "2147483648",
    "9223372036854775807",
    "18446744073709551615",
];

/// 32-bit words that binary readers trip on.
const ODD_WORDS: &[u32] = &[
    0,
    1,
    2,
    3,
    8,
    12,
    255,
    0x7FFF_FFFF,
    0x8000_0000,
    0xFFFF_FFFF,
    0xFFFF_FFF9,
    0x0001_0000,
    0x4000_0000,
];

/// A file's bytes, shown as a byte string (so that a failing case reads as text where it
/// is text).
#[derive(Clone)]
struct Bytes(Vec<u8>);

impl std::fmt::Debug for Bytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "b\"{}\"", self.0.escape_ascii())
    }
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.0
    }
}

impl AsRef<[u8]> for Bytes {
    fn as_ref(&self) -> &[u8] {
        &self.0
    }
}

/// One edit of a valid input.
#[derive(Debug, Clone)]
enum Edit {
    Flip(Index, u8),
    Set(Index, u8),
    Word(Index, u32),
    Insert(Index, Vec<u8>),
    Remove(Index, usize),
    Truncate(Index),
    /// Replaces one number (a run of digits, signs, dots and `e`) with other text.
    Number(Index, &'static str),
}

/// An edit that keeps text well-formed: one number replaced by one of `numbers`.
fn value_edit(numbers: &'static [&'static str]) -> impl Strategy<Value = Edit> {
    (any::<Index>(), prop::sample::select(numbers)).prop_map(|(i, s)| Edit::Number(i, s))
}

fn odd_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        vec(any::<u8>(), 1..12),
        prop::sample::select(ODD_TEXT).prop_map(|s| s.as_bytes().to_vec()),
        prop::sample::select(ODD_WORDS).prop_map(|w| w.to_le_bytes().to_vec()),
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<Index>(), 0u8..8).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        (any::<Index>(), prop::sample::select(ODD_WORDS)).prop_map(|(i, w)| Edit::Word(i, w)),
        (any::<Index>(), odd_bytes()).prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<Index>(), 1usize..16).prop_map(|(i, n)| Edit::Remove(i, n)),
        any::<Index>().prop_map(Edit::Truncate),
        (any::<Index>(), prop::sample::select(ODD_TEXT)).prop_map(|(i, s)| Edit::Number(i, s)),
    ]
}

fn is_number_byte(b: u8) -> bool {
    b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.' | b'e' | b'E')
}

fn apply(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for e in edits {
        let n = v.len();
        match e {
            Edit::Flip(i, bit) if n > 0 => v[i.index(n)] ^= 1 << bit,
            Edit::Set(i, b) if n > 0 => v[i.index(n)] = *b,
            Edit::Word(i, w) if n >= 4 => {
                // Aligned, as binary headers' fields are.
                let at = (i.index(n - 3)) & !3;
                v[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
            Edit::Insert(i, bytes) => {
                let at = i.index(n + 1);
                v.splice(at..at, bytes.iter().copied());
            }
            Edit::Remove(i, len) if n > 0 => {
                let at = i.index(n);
                v.drain(at..(at + len).min(n));
            }
            Edit::Truncate(i) => v.truncate(i.index(n + 1)),
            Edit::Number(i, text) => {
                // Runs with a digit, not part of a word (`u1`, `x2` are names).
                let word = |b: u8| b.is_ascii_alphabetic() || b == b'_';
                let mut runs = Vec::new();
                let mut k = 0;
                while k < n {
                    if is_number_byte(v[k]) && (k == 0 || !word(v[k - 1])) {
                        let start = k;
                        while k < n && is_number_byte(v[k]) {
                            k += 1;
                        }
                        let number = v[start..k].iter().any(u8::is_ascii_digit);
                        if number && (k == n || !word(v[k])) {
                            runs.push(start..k);
                        }
                    } else {
                        k += 1;
                    }
                }
                if !runs.is_empty() {
                    let r = runs[i.index(runs.len())].clone();
                    v.splice(r, text.bytes());
                }
            }
            _ => {}
        }
    }
    v
}

/// Arbitrary bytes, or one of `seeds` with a few edits: any edits (which mostly break the
/// format, testing the parsers) or numbers swapped for odd ones (which mostly keep it,
/// testing what the readers accept).
fn fuzzed(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Bytes> {
    fuzzed_with(seeds, ODD_NUMBERS)
}

/// As [`fuzzed`], swapping numbers for `numbers`.
fn fuzzed_with(
    seeds: Vec<Vec<u8>>,
    numbers: &'static [&'static str],
) -> impl Strategy<Value = Bytes> {
    let seed = prop::sample::select(seeds);
    let broken = (seed.clone(), vec(edit(), 1..4)).prop_map(|(s, e)| apply(&s, &e));
    let odd = (seed, vec(value_edit(numbers), 1..3)).prop_map(|(s, e)| apply(&s, &e));
    prop_oneof![1 => vec(any::<u8>(), 0..512), 2 => broken, 2 => odd].prop_map(Bytes)
}

/// One of `choices` (a value and whether it is usable), usable ones three times as often.
fn mostly_usable<T: Clone + std::fmt::Debug + 'static>(
    choices: Vec<(T, bool)>,
) -> impl Strategy<Value = (T, bool)> {
    let usable: Vec<(T, bool)> = choices.iter().filter(|c| c.1).cloned().collect();
    prop_oneof![3 => prop::sample::select(usable), 1 => prop::sample::select(choices)]
}

/// Counts a header may claim: small, at the edges of integer types, or far past the file.
fn odd_count() -> impl Strategy<Value = u64> {
    prop_oneof![
        0u64..8,
        prop::sample::select(vec![
            255u64,
            65_535,
            65_536,
            1 << 20,
            (1 << 31) - 1,
            1 << 31,
            (1 << 32) - 1,
            1 << 32,
            (1 << 62) + 1,
            u64::MAX,
        ]),
        any::<u64>(),
    ]
}

// ---------------------------------------------------------------------------------------
// Checks of what an `Ok` promises.

fn check_rotation(what: &str, pose: &Pose) -> Result<(), TestCaseError> {
    prop_assert!(pose.is_finite(), "{what}: pose is not finite: {pose:?}");
    prop_assert!(
        (pose.rotation.length() - 1.0).abs() < 1e-3,
        "{what}: rotation is not a unit quaternion: {pose:?}"
    );
    Ok(())
}

fn check_mesh(what: &str, mesh: &TriangleMesh) -> Result<(), TestCaseError> {
    let n = mesh.positions.len() as u32;
    prop_assert!(!mesh.triangles.is_empty(), "{what}: Ok without triangles");
    prop_assert!(
        mesh.triangles.iter().flatten().all(|&i| i < n),
        "{what}: a triangle indexes past {n} vertices"
    );
    prop_assert!(
        mesh.positions.iter().all(|p| p.is_finite()),
        "{what}: a vertex is not finite"
    );
    Ok(())
}

fn tetrahedron() -> TriangleMesh {
    TriangleMesh::new(
        vec![
            Vec3::ZERO,
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(0.0, 0.1, 0.0),
            Vec3::new(0.0, 0.0, 0.1),
        ],
        vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    )
    .unwrap()
}

/// 3×3 matrices (row-major) that a pose file may hold, and whether each is a rotation.
const MATRICES: &[([f64; 9], bool)] = &[
    ([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], true),
    ([0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], true),
    ([1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0], true),
    // A shear and a scaling, both of determinant 1.
    ([1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], false),
    ([2.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0], false),
    // Unit columns, not orthogonal: determinant 0.707 and 0.
    (
        [
            1.0,
            FRAC_1_SQRT_2,
            0.0,
            0.0,
            FRAC_1_SQRT_2,
            0.0,
            0.0,
            0.0,
            1.0,
        ],
        false,
    ),
    ([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], false),
    // A reflection, zeros, and a value past `f32`.
    ([-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0], false),
    ([0.0; 9], false),
    ([1e39, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], false),
];

/// Translations (any unit), and whether each is usable: past `f32` is not.
const TRANSLATIONS: &[([f64; 3], bool)] = &[
    ([0.0, 0.0, 0.8], true),
    ([-0.1, 0.2, 1.5], true),
    ([0.0, 0.0, 0.0], true),
    ([0.0, 0.0, 1e39], false),
    ([-1e300, 0.0, 1.0], false),
];

fn odd_pose() -> impl Strategy<Value = ([f64; 9], [f64; 3], bool)> {
    (
        mostly_usable(MATRICES.to_vec()),
        mostly_usable(TRANSLATIONS.to_vec()),
    )
        .prop_map(|((r, r_ok), (t, t_ok))| (r, t, r_ok && t_ok))
}

// ---------------------------------------------------------------------------------------
// PNG: colour, depth and label images.

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in bytes {
        a = (a + u32::from(x)) % 65_521;
        b = (b + a) % 65_521;
    }
    (b << 16) | a
}

/// A zlib stream of `data` in stored (uncompressed) deflate blocks.
fn zlib_stored(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x78, 0x01];
    let mut chunks = data.chunks(65_535).peekable();
    if chunks.peek().is_none() {
        out.extend([1, 0, 0, 0xFF, 0xFF]);
    }
    while let Some(c) = chunks.next() {
        out.push(u8::from(chunks.peek().is_none()));
        let len = c.len() as u16;
        out.extend(len.to_le_bytes());
        out.extend((!len).to_le_bytes());
        out.extend(c);
    }
    out.extend(adler32(data).to_be_bytes());
    out
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend((data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend(data);
    out.extend(&body);
    out.extend(crc32(&body).to_be_bytes());
}

/// A PNG with the given header fields, valid checksums and `pixels` as its (zlib-wrapped)
/// image data: the header may claim any size.
fn forged_png(
    width: u32,
    height: u32,
    depth: u8,
    colour: u8,
    interlace: u8,
    pixels: &[u8],
) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend(width.to_be_bytes());
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([depth, colour, 0, 0, interlace]);
    png_chunk(&mut out, b"IHDR", &ihdr);
    if colour == 3 {
        png_chunk(&mut out, b"PLTE", &[0, 0, 0, 255, 255, 255]);
    }
    png_chunk(&mut out, b"IDAT", &zlib_stored(pixels));
    png_chunk(&mut out, b"IEND", &[]);
    out
}

fn png_seeds() -> Vec<Vec<u8>> {
    let rgb = RgbImage {
        width: 4,
        height: 3,
        rgb: (0..36).map(|i| (i * 7) as u8).collect(),
    };
    let values: Vec<u16> = (0..12).map(|i| i * 1000).collect();
    let labels: Vec<u8> = (0..12).collect();
    vec![
        written("png", |p| write_rgb_png(p, &rgb).unwrap()),
        written("png", |p| write_u16_png(p, 4, 3, &values).unwrap()),
        written("png", |p| write_u8_png(p, 4, 3, &labels).unwrap()),
        forged_png(3, 2, 1, 3, 0, &[0, 0b1010_0000, 0, 0b0100_0000]),
    ]
}

fn forged_png_input() -> impl Strategy<Value = Bytes> {
    let side = prop_oneof![
        1u32..8,
        prop::sample::select(vec![
            0u32,
            4096,
            65_535,
            1 << 20,
            (1 << 31) - 1,
            1 << 31,
            u32::MAX
        ]),
    ];
    (
        side.clone(),
        side,
        prop::sample::select(vec![1u8, 2, 4, 8, 16, 3]),
        prop::sample::select(vec![0u8, 2, 3, 4, 6, 1]),
        0u8..3,
        vec(any::<u8>(), 0..64),
    )
        .prop_map(|(w, h, d, c, i, px)| Bytes(forged_png(w, h, d, c, i, &px)))
}

fn check_png(bytes: &[u8]) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("png", bytes, |path| {
        let rgb = bounded("load_rgb_png", len, PNG_PER_BYTE, || {
            load_rgb_png(path, None)
        })?;
        if let Ok(img) = rgb {
            prop_assert_eq!(img.rgb.len(), img.width as usize * img.height as usize * 3);
        }
        let depth = bounded("load_depth_png", len, PNG_PER_BYTE, || {
            load_depth_png(path, 1000.0, None)
        })?;
        if let Ok(img) = depth {
            prop_assert_eq!(
                img.depth_m().len(),
                img.width() as usize * img.height() as usize
            );
        }
        let labels = bounded("load_label_png", len, PNG_PER_BYTE, || {
            load_label_png(path, Some((4, 3)))
        })?;
        if let Ok(img) = labels {
            prop_assert_eq!((img.width, img.height), (4, 3));
            prop_assert_eq!(img.labels.len(), 12);
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn png_readers_return_ok_or_err(bytes in fuzzed(png_seeds())) {
        check_png(&bytes)?;
    }

    #[test]
    fn png_readers_bound_claimed_sizes(bytes in forged_png_input()) {
        check_png(&bytes)?;
    }
}

// ---------------------------------------------------------------------------------------
// MATLAB 5 `-meta.mat` (YCB-Video).

type MatVars = Vec<(&'static str, Vec<usize>, Vec<f64>)>;

/// The variables of a YCB-Video meta file with `n` objects at identity rotations.
fn meta_values(n: usize) -> MatVars {
    let mut poses = Vec::new();
    for k in 0..n {
        // Column-major 3×4: identity rotation, translation (0, 0, 1 + k).
        poses.extend([
            1.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            1.0 + k as f64,
        ]);
    }
    vec![
        (
            "cls_indexes",
            vec![n, 1],
            (1..=n).map(|k| k as f64).collect::<Vec<_>>(),
        ),
        ("factor_depth", vec![1, 1], vec![10_000.0]),
        (
            "intrinsic_matrix",
            vec![3, 3],
            vec![1066.0, 0.0, 0.0, 0.0, 1067.0, 0.0, 312.0, 241.0, 1.0],
        ),
        ("poses", vec![3, 4, n], poses),
    ]
}

fn mat_file(vars: &MatVars) -> Vec<u8> {
    written("mat", |p| {
        let variables: Vec<MatVariable> = vars
            .iter()
            .map(|(name, dims, values)| MatVariable {
                name,
                dims: dims.clone(),
                values: values.clone(),
            })
            .collect();
        write_mat(p, &variables).unwrap();
    })
}

fn meta_vars(n: usize, dims_override: Option<(usize, Vec<usize>)>) -> Vec<u8> {
    let mut vars = meta_values(n);
    if let Some((k, dims)) = dims_override {
        let k = k % vars.len();
        vars[k].1 = dims;
    }
    mat_file(&vars)
}

/// The same file with every variable wrapped in a zlib-compressed element (type 15), as
/// MATLAB writes them.
fn compressed_mat(plain: &[u8]) -> Vec<u8> {
    let mut out = plain[..128].to_vec();
    let mut at = 128;
    while at + 8 <= plain.len() {
        let size = u32::from_le_bytes(plain[at + 4..at + 8].try_into().unwrap()) as usize;
        let element = &plain[at..(at + 8 + size).min(plain.len())];
        let z = zlib_stored(element);
        out.extend(15u32.to_le_bytes());
        out.extend((z.len() as u32).to_le_bytes());
        out.extend(z);
        at += 8 + size;
    }
    out
}

fn mat_seeds() -> Vec<Vec<u8>> {
    let one = meta_vars(1, None);
    let two = meta_vars(2, None);
    vec![compressed_mat(&two), compressed_mat(&one), one, two]
}

fn mat_huge_dims() -> impl Strategy<Value = Bytes> {
    let dim = prop_oneof![
        0usize..5,
        prop::sample::select(vec![
            65_536usize,
            (1 << 31) - 1,
            1 << 31,
            (1 << 32) - 1,
            0xFFFF_FFFF_FFFF_FFFF,
        ]),
    ];
    (0usize..4, vec(dim, 2..4), any::<bool>()).prop_map(|(k, dims, zip)| {
        let plain = meta_vars(2, Some((k, dims)));
        Bytes(if zip { compressed_mat(&plain) } else { plain })
    })
}

/// A well-formed meta file of odd values (poses from [`MATRICES`] and [`TRANSLATIONS`],
/// odd classes, depth factors and focal lengths), and whether every value is usable.
fn mat_odd_values() -> impl Strategy<Value = (Bytes, bool)> {
    let class = mostly_usable(vec![
        (1.0, true),
        (21.0, true),
        (65_535.0, true),
        (0.0, false),
        (-1.0, false),
        (1.5, false),
        (65_536.0, false),
        (f64::NAN, false),
    ]);
    let factor = mostly_usable(vec![
        (10_000.0, true),
        (1.0, true),
        (0.0, false),
        (-1.0, false),
        (f64::NAN, false),
        (f64::INFINITY, false),
        (1e39, false),
    ]);
    let focal = mostly_usable(vec![
        (1066.0, true),
        (0.0, false),
        (-500.0, false),
        (f64::NAN, false),
        (1e39, false),
    ]);
    (vec((odd_pose(), class), 1..4), factor, focal, any::<bool>()).prop_map(
        |(objects, (factor, factor_ok), (fx, fx_ok), zip)| {
            let n = objects.len();
            let mut vars = meta_values(n);
            let mut ok = factor_ok && fx_ok;
            vars[0].2 = objects.iter().map(|(_, (c, _))| *c).collect();
            vars[1].2 = vec![factor];
            vars[2].2[0] = fx;
            vars[3].2.clear();
            for ((r, t, pose_ok), (_, class_ok)) in &objects {
                ok &= *pose_ok && *class_ok;
                // Column-major 3×4 from the row-major rotation.
                for c in 0..3 {
                    vars[3].2.extend([r[c], r[3 + c], r[6 + c]]);
                }
                vars[3].2.extend(t);
            }
            let plain = mat_file(&vars);
            (Bytes(if zip { compressed_mat(&plain) } else { plain }), ok)
        },
    )
}

fn check_mat(bytes: &[u8]) -> Result<(), TestCaseError> {
    check_mat_expecting(bytes, None)
}

/// Reads a meta file; with `usable`, it must be `Ok` exactly when every value is usable.
fn check_mat_expecting(bytes: &[u8], usable: Option<bool>) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("mat", bytes, |path| {
        let meta = bounded("read_meta", len, MAT_PER_BYTE, || read_meta(path))?;
        if let Some(usable) = usable {
            prop_assert_eq!(meta.is_ok(), usable, "read_meta gave {:?}", meta);
        }
        if let Ok(m) = meta {
            prop_assert!(m.intrinsics.iter().all(|v| v.is_finite()));
            prop_assert!(m.intrinsics[0] > 0.0 && m.intrinsics[1] > 0.0);
            prop_assert!(m.factor_depth.is_finite() && m.factor_depth > 0.0);
            for (class, pose) in &m.poses {
                prop_assert!(*class >= 1);
                check_rotation("read_meta", pose)?;
            }
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn mat_meta_returns_ok_or_err(bytes in fuzzed(mat_seeds())) {
        check_mat(&bytes)?;
    }

    #[test]
    fn mat_meta_bounds_claimed_dimensions(bytes in mat_huge_dims()) {
        check_mat(&bytes)?;
    }

    #[test]
    fn mat_meta_rejects_odd_values((bytes, usable) in mat_odd_values()) {
        check_mat_expecting(&bytes, Some(usable))?;
    }
}

// ---------------------------------------------------------------------------------------
// YCB-Video `-box.txt` and `points.xyz`.

fn check_boxes(bytes: &[u8]) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("txt", bytes, |path| {
        let boxes = bounded("read_boxes", len, PER_BYTE, || read_boxes(path))?;
        for d in boxes.iter().flatten() {
            let b = d.bbox;
            prop_assert!(
                [b.x1, b.y1, b.x2, b.y2].iter().all(|v| v.is_finite()),
                "read_boxes: a box is not finite: {b:?}"
            );
        }
        let points = bounded("load_xyz", len, PER_BYTE, || load_xyz(path))?;
        if let Ok(points) = points {
            prop_assert!(!points.is_empty() && points.iter().all(|p| p.is_finite()));
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn ycb_box_and_xyz_return_ok_or_err(bytes in fuzzed(vec![
        b"002_master_chef_can 10 20 30 40\n011_banana 1.5 2.5 3.5 4.5\n".to_vec(),
        b"0.01 -0.02 0.03\n# comment\n\n1e-3 2e-3 3e-3\n".to_vec(),
    ])) {
        check_boxes(&bytes)?;
    }
}

// ---------------------------------------------------------------------------------------
// PLY.

fn ply_seeds() -> Vec<Vec<u8>> {
    let mesh = tetrahedron();
    let colours = [[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]];
    vec![
        written("ply", |p| write_ply(p, &mesh, None, 0.001).unwrap()),
        written("ply", |p| write_ply(p, &mesh, Some(&colours), 1.0).unwrap()),
        b"ply\nformat ascii 1.0\ncomment tiny\nelement vertex 4\nproperty float x\n\
          property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
          property uchar blue\nelement face 2\nproperty list uchar int vertex_indices\n\
          end_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n0 0 1 1 2 3\n\
          3 0 1 2\n4 0 1 2 3\n"
            .to_vec(),
    ]
}

/// A PLY header with odd element counts and list types over a short body.
fn ply_claims() -> impl Strategy<Value = Bytes> {
    let scalar = prop::sample::select(vec![
        "char", "uchar", "short", "ushort", "int", "uint", "float", "double",
    ]);
    (
        any::<bool>(),
        odd_count(),
        odd_count(),
        scalar.clone(),
        scalar,
        any::<bool>(),
        vec(any::<u8>(), 0..96),
    )
        .prop_map(|(binary, nv, nf, count_type, item_type, extra, body)| {
            let format = if binary {
                "binary_little_endian"
            } else {
                "ascii"
            };
            let mut header = format!(
                "ply\nformat {format} 1.0\nelement vertex {nv}\nproperty float x\n\
                 property float y\nproperty float z\nelement face {nf}\n\
                 property list {count_type} {item_type} vertex_indices\n"
            );
            if extra {
                // An element without properties: its entries take no bytes.
                header.push_str(&format!("element nothing {nv}\n"));
            }
            header.push_str("end_header\n");
            let mut bytes = header.into_bytes();
            if binary {
                bytes.extend(body);
            } else {
                let text: Vec<String> = body
                    .iter()
                    .map(|b| (i32::from(*b) - 3).to_string())
                    .collect();
                bytes.extend(text.join(" ").bytes());
            }
            Bytes(bytes)
        })
}

fn check_ply(bytes: &[u8]) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("ply", bytes, |path| {
        let ply = bounded("load_ply", len, PER_BYTE, || load_ply(path, 0.001))?;
        if let Ok(p) = ply {
            check_mesh("load_ply", &p.mesh)?;
            if let Some(c) = &p.colors {
                prop_assert_eq!(c.len(), p.mesh.positions.len());
            }
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn ply_returns_ok_or_err(bytes in fuzzed(ply_seeds())) {
        check_ply(&bytes)?;
    }

    #[test]
    fn ply_bounds_claimed_counts(bytes in ply_claims()) {
        check_ply(&bytes)?;
    }
}

// ---------------------------------------------------------------------------------------
// OBJ and STL.

fn obj_seeds() -> Vec<Vec<u8>> {
    vec![
        written("obj", |p| write_obj(p, &tetrahedron()).unwrap()),
        b"# odd but valid\nmtllib missing.mtl\no a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n\
          vt 0 0\nvn 0 0 1\nusemtl none\ng side\nf 1/1/1 2/1/1 3/1/1\nf -4 -3 -1\n\
          f 1//1 3//1 4//1 2//1\nl 1 2\np 3\n"
            .to_vec(),
    ]
}

fn stl_seeds() -> Vec<Vec<u8>> {
    vec![
        written("stl", |p| write_stl(p, &tetrahedron()).unwrap()),
        b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
          vertex 0 1 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\n\
          vertex 0 0 0\nvertex 0 1 0\nvertex 0 0 1\nendloop\nendfacet\nendsolid t\n"
            .to_vec(),
    ]
}

/// OBJ lines that point at what is not there: huge or zero indices, material files that
/// are not regular files.
fn obj_claims() -> impl Strategy<Value = Bytes> {
    let line = prop_oneof![
        Just("v 0 0 0".to_string()),
        Just("v 1 0 0".to_string()),
        Just("v nan 0 0".to_string()),
        Just("vt 0.5 0.5".to_string()),
        Just("vn 0 0 1".to_string()),
        Just("mtllib /dev/zero".to_string()),
        Just("mtllib .".to_string()),
        Just("usemtl m".to_string()),
        Just("o x".to_string()),
        (vec(prop::sample::select(ODD_TEXT), 1..6)).prop_map(|t| format!("f {}", t.join(" "))),
        (vec(-6i64..6, 1..6), vec(-3i64..3, 1..6)).prop_map(|(a, b)| {
            let parts: Vec<String> = a
                .iter()
                .zip(b.iter().cycle())
                .map(|(x, y)| format!("{x}/{y}/{x}"))
                .collect();
            format!("f {}", parts.join(" "))
        }),
    ];
    vec(line, 0..16).prop_map(|lines| Bytes(lines.join("\n").into_bytes()))
}

fn check_obj(bytes: &[u8]) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("obj", bytes, |path| {
        let obj = bounded("load_obj", len, PER_BYTE, || load_obj(path))?;
        if let Ok(m) = obj {
            check_mesh("load_obj", &m)?;
        }
        Ok(())
    })
}

fn check_stl(bytes: &[u8]) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("stl", bytes, |path| {
        let stl = bounded("load_stl", len, PER_BYTE, || load_stl(path))?;
        if let Ok(m) = stl {
            check_mesh("load_stl", &m)?;
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn obj_returns_ok_or_err(bytes in fuzzed(obj_seeds())) {
        check_obj(&bytes)?;
    }

    #[test]
    fn obj_bounds_odd_lines(bytes in obj_claims()) {
        check_obj(&bytes)?;
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn stl_returns_ok_or_err(bytes in fuzzed(stl_seeds())) {
        check_stl(&bytes)?;
    }

    #[test]
    fn stl_bounds_claimed_counts(count in odd_count(), body in vec(any::<u8>(), 0..200)) {
        let mut bytes = vec![b' '; 80];
        bytes.extend((count as u32).to_le_bytes());
        bytes.extend(body);
        check_stl(&bytes)?;
    }
}

// ---------------------------------------------------------------------------------------
// glTF and GLB.

const BASE64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

fn base64(bytes: &[u8]) -> String {
    let mut out = String::new();
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..=c.len() {
            out.push(BASE64[(n >> (18 - 6 * k) & 63) as usize] as char);
        }
        for _ in c.len()..3 {
            out.push('=');
        }
    }
    out
}

/// A triangle's buffer: three VEC3 float positions and three u16 indices (42 bytes, padded
/// to 44).
fn triangle_buffer() -> Vec<u8> {
    let mut b = Vec::new();
    for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        for v in p {
            b.extend(v.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2] {
        b.extend(i.to_le_bytes());
    }
    b.extend([0, 0]);
    b
}

/// The fields of a one-mesh glTF document that the fuzzing varies.
#[derive(Debug, Clone)]
struct GltfDoc {
    position_count: u64,
    index_count: u64,
    position_type: &'static str,
    position_component: u32,
    index_component: u32,
    stride: Option<u64>,
    accessor_offset: u64,
    view_length: u64,
    buffer_length: u64,
    sparse: Option<u64>,
    /// Children of nodes 0, 1 and 2 (may form cycles or share a child).
    children: [Vec<u32>; 3],
    /// `None`: an embedded data URI; else this external URI.
    uri: Option<&'static str>,
}

impl Default for GltfDoc {
    fn default() -> Self {
        Self {
            position_count: 3,
            index_count: 3,
            position_type: "VEC3",
            position_component: 5126,
            index_component: 5123,
            stride: None,
            accessor_offset: 0,
            view_length: 36,
            buffer_length: 44,
            sparse: None,
            children: [vec![1], vec![], vec![]],
            uri: None,
        }
    }
}

impl GltfDoc {
    fn json(&self, glb: bool) -> String {
        let uri = match (glb, self.uri) {
            (true, _) => String::new(),
            (false, Some(u)) => format!(r#""uri": "{u}", "#),
            (false, None) => format!(
                r#""uri": "data:application/octet-stream;base64,{}", "#,
                base64(&triangle_buffer())
            ),
        };
        let stride = self
            .stride
            .map(|s| format!(r#", "byteStride": {s}"#))
            .unwrap_or_default();
        let sparse = self
            .sparse
            .map(|n| {
                format!(
                    r#", "sparse": {{"count": {n}, "indices": {{"bufferView": 1, "componentType": 5123}},
                       "values": {{"bufferView": 0}}}}"#
                )
            })
            .unwrap_or_default();
        let children = |k: usize| {
            let c: Vec<String> = self.children[k].iter().map(u32::to_string).collect();
            format!("[{}]", c.join(", "))
        };
        format!(
            r#"{{"asset": {{"version": "2.0"}}, "scene": 0, "scenes": [{{"nodes": [0]}}],
  "nodes": [{{"mesh": 0, "children": {c0}}}, {{"mesh": 0, "translation": [0, 0, 1], "children": {c1}}},
            {{"children": {c2}}}],
  "meshes": [{{"primitives": [{{"attributes": {{"POSITION": 0}}, "indices": 1}}]}}],
  "accessors": [
    {{"bufferView": 0, "byteOffset": {off}, "componentType": {pc}, "count": {pn}, "type": "{pt}",
      "min": [0, 0, 0], "max": [1, 1, 0]{sparse}}},
    {{"bufferView": 1, "componentType": {ic}, "count": {inn}, "type": "SCALAR"}}
  ],
  "bufferViews": [
    {{"buffer": 0, "byteOffset": 0, "byteLength": {vl}{stride}}},
    {{"buffer": 0, "byteOffset": 36, "byteLength": 6}}
  ],
  "buffers": [{{{uri}"byteLength": {bl}}}]
}}"#,
            c0 = children(0),
            c1 = children(1),
            c2 = children(2),
            off = self.accessor_offset,
            pc = self.position_component,
            pn = self.position_count,
            pt = self.position_type,
            ic = self.index_component,
            inn = self.index_count,
            vl = self.view_length,
            bl = self.buffer_length,
        )
    }

    fn glb(&self) -> Vec<u8> {
        let mut json = self.json(true).into_bytes();
        while !json.len().is_multiple_of(4) {
            json.push(b' ');
        }
        let bin = triangle_buffer();
        let total = 12 + 8 + json.len() + 8 + bin.len();
        let mut out = b"glTF".to_vec();
        out.extend(2u32.to_le_bytes());
        out.extend((total as u32).to_le_bytes());
        out.extend((json.len() as u32).to_le_bytes());
        out.extend(b"JSON");
        out.extend(json);
        out.extend((bin.len() as u32).to_le_bytes());
        out.extend(b"BIN\0");
        out.extend(bin);
        out
    }
}

fn gltf_seeds() -> Vec<Vec<u8>> {
    let doc = GltfDoc::default();
    vec![doc.json(false).into_bytes(), doc.glb()]
}

fn gltf_docs() -> impl Strategy<Value = (GltfDoc, bool)> {
    let count = prop_oneof![3 => Just(3u64), 1 => odd_count().prop_map(|c| c.min(1 << 53))];
    let length = prop_oneof![3 => Just(44u64), 1 => odd_count().prop_map(|c| c.min(1 << 53))];
    let child = vec(0u32..3, 0..3);
    (
        (count.clone(), count, length.clone(), length),
        (
            prop::sample::select(vec!["VEC3", "VEC2", "VEC4", "SCALAR", "MAT4"]),
            prop::sample::select(vec![5126u32, 5120, 5121, 5122, 5123, 5125]),
            prop::sample::select(vec![5123u32, 5121, 5125, 5126, 5120]),
        ),
        (
            prop::option::of(prop::sample::select(vec![4u64, 8, 12, 16, 252])),
            prop::sample::select(vec![0u64, 4, 12, 36, 1 << 31]),
            prop::option::weighted(0.2, odd_count().prop_map(|c| c.min(1 << 53))),
        ),
        [child.clone(), child.clone(), child],
        prop::option::weighted(
            0.3,
            prop::sample::select(vec!["/dev/zero", ".", "missing.bin", "/proc/self/mem"]),
        ),
        any::<bool>(),
    )
        .prop_map(
            |((pn, inn, vl, bl), (pt, pc, ic), (stride, off, sparse), children, uri, glb)| {
                (
                    GltfDoc {
                        position_count: pn,
                        index_count: inn,
                        position_type: pt,
                        position_component: pc,
                        index_component: ic,
                        stride,
                        accessor_offset: off,
                        view_length: vl,
                        buffer_length: bl,
                        sparse,
                        children,
                        uri,
                    },
                    glb,
                )
            },
        )
}

fn check_gltf(bytes: &[u8], ext: &str) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file(ext, bytes, |path| {
        let mesh = bounded("load_gltf", len, PER_BYTE, || load_gltf(path))?;
        if let Ok(m) = mesh {
            check_mesh("load_gltf", &m)?;
        }
        let by_ext = bounded("load_mesh", len, PER_BYTE, || load_mesh(path))?;
        if let Ok(m) = by_ext {
            check_mesh("load_mesh", &m)?;
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn gltf_returns_ok_or_err(bytes in fuzzed(gltf_seeds())) {
        let ext = if bytes.starts_with(b"glTF") { "glb" } else { "gltf" };
        check_gltf(&bytes, ext)?;
    }

    #[test]
    fn gltf_bounds_claimed_sizes((doc, glb) in gltf_docs()) {
        if glb {
            check_gltf(&doc.glb(), "glb")?;
        } else {
            check_gltf(doc.json(false).as_bytes(), "gltf")?;
        }
    }
}

// ---------------------------------------------------------------------------------------
// NPY (LUMBER `seg/`).

fn npy_seeds() -> Vec<Vec<u8>> {
    let values: Vec<u8> = (0..12).collect();
    vec![written("npy", |p| write_npy_u8(p, 4, 3, &values).unwrap())]
}

/// An NPY file whose header claims a shape, in any version's layout.
fn npy_claims() -> impl Strategy<Value = Bytes> {
    (
        prop::sample::select(vec![1u8, 2, 3, 4]),
        odd_count(),
        odd_count(),
        prop::option::weighted(0.2, odd_count()),
        vec(any::<u8>(), 0..64),
    )
        .prop_map(|(version, h, w, claimed_len, data)| {
            let header =
                format!("{{'descr': '|u1', 'fortran_order': False, 'shape': ({h}, {w}), }}\n");
            let mut bytes = b"\x93NUMPY".to_vec();
            bytes.extend([version, 0]);
            let len = claimed_len.unwrap_or(header.len() as u64);
            if version == 1 {
                bytes.extend((len as u16).to_le_bytes());
            } else {
                bytes.extend((len as u32).to_le_bytes());
            }
            bytes.extend(header.bytes());
            bytes.extend(data);
            Bytes(bytes)
        })
}

fn check_npy(bytes: &[u8]) -> Result<(), TestCaseError> {
    let len = bytes.len();
    with_file("npy", bytes, |path| {
        let npy = bounded("read_npy_u8", len, PER_BYTE, || read_npy_u8(path))?;
        if let Ok((w, h, values)) = npy {
            prop_assert_eq!(values.len() as u64, u64::from(w) * u64::from(h));
        }
        Ok(())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn npy_returns_ok_or_err(bytes in fuzzed(npy_seeds())) {
        check_npy(&bytes)?;
    }

    #[test]
    fn npy_bounds_claimed_shapes(bytes in npy_claims()) {
        check_npy(&bytes)?;
    }
}

// ---------------------------------------------------------------------------------------
// BOP scene files.

const BOP_CAMERA: &str = r#"{"0": {"cam_K": [500.0, 0.0, 2.0, 0.0, 500.0, 1.5, 0.0, 0.0, 1.0], "depth_scale": 0.1},
 "3": {"cam_K": [400, 0, 2, 0, 400, 1, 0, 0, 1], "depth_scale": 1}}"#;
const BOP_GT: &str = r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 800], "obj_id": 1},
       {"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [10, 0, 900], "obj_id": 2}],
 "3": [{"cam_R_m2c": [1, 0, 0, 0, 0, -1, 0, 1, 0], "cam_t_m2c": [0, 5, 700], "obj_id": 1}]}"#;
const BOP_GT_INFO: &str = r#"{"0": [{"bbox_visib": [0, 0, 2, 2], "visib_fract": 0.5}, {"bbox_visib": [-1, -1, 0, 0], "visib_fract": 0.0}],
 "3": [{"bbox_visib": [1, 1, 3, 2], "visib_fract": 1.0}]}"#;
const BOP_MODELS_INFO: &str = r#"{"1": {"diameter": 100.0, "symmetries_discrete": [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]},
 "2": {"diameter": 50.0, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}"#;
const BOP_FILES: [&str; 4] = [
    "scene_camera.json",
    "scene_gt.json",
    "scene_gt_info.json",
    "models_info.json",
];

/// A BOP scene of 4×3 images (frames 0 and 3) under `root/scenes/000001`, models in
/// `root/models`.
fn bop_scene(root: &Path) -> PathBuf {
    let scene = root.join("scenes").join("000001");
    for sub in ["rgb", "depth", "mask_visib"] {
        std::fs::create_dir_all(scene.join(sub)).unwrap();
    }
    std::fs::create_dir_all(root.join("models")).unwrap();
    let rgb = RgbImage {
        width: 4,
        height: 3,
        rgb: vec![90; 36],
    };
    for id in ["000000", "000003"] {
        write_rgb_png(&scene.join("rgb").join(format!("{id}.png")), &rgb).unwrap();
        write_u16_png(
            &scene.join("depth").join(format!("{id}.png")),
            4,
            3,
            &[8000; 12],
        )
        .unwrap();
        write_u8_png(
            &scene.join("mask_visib").join(format!("{id}_000000.png")),
            4,
            3,
            &[0, 255, 255, 0, 0, 255, 255, 0, 0, 0, 0, 0],
        )
        .unwrap();
    }
    scene
}

fn bop_texts() -> [&'static str; 4] {
    [BOP_CAMERA, BOP_GT, BOP_GT_INFO, BOP_MODELS_INFO]
}

thread_local! {
    /// A test's scene, its images written once (each case writes the four files anew);
    /// removed when the test's thread ends.
    static BOP_SCENE: (Scratch, PathBuf) = {
        let root = Scratch(scratch_path("bop", "d"));
        let scene = bop_scene(&root.0);
        (root, scene)
    };
}

/// Writes the four files and reads every frame; with `usable`, frame 0 must read exactly
/// when every value is usable.
fn check_bop(scene: &Path, files: &[Bytes; 4], usable: Option<bool>) -> Result<(), TestCaseError> {
    let models = scene.join("..").join("..").join("models");
    for (k, (name, data)) in BOP_FILES.iter().zip(files).enumerate() {
        let dir = if k == 3 { &models } else { scene };
        std::fs::write(dir.join(name), data).unwrap();
    }
    let len = files.iter().map(|f| f.len()).sum::<usize>() + 4 * 1024; // and the images
    bounded(
        "BopScene",
        len,
        PER_BYTE,
        || -> Result<(), TestCaseError> {
            let _ = read_models_info(&models.join("models_info.json"));
            let opened = BopScene::open(scene, None);
            if usable.is_some() {
                prop_assert!(opened.is_ok(), "BopScene::open: {:?}", opened.err());
            }
            let Ok(seq) = opened else {
                return Ok(());
            };
            let _ = seq.model_info("obj_000001");
            for i in 0..seq.len() {
                let frame = seq.frame(i);
                if let Some(usable) = usable.filter(|_| i == 0) {
                    prop_assert_eq!(frame.is_ok(), usable, "frame 0: {:?}", frame.as_ref().err());
                }
                let Ok(frame) = frame else { continue };
                let c = frame.camera;
                prop_assert!(
                    [c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite())
                        && c.fx > 0.0
                        && c.fy > 0.0,
                    "BopScene: frame {i} has camera {c:?}"
                );
                for g in &frame.ground_truth {
                    check_rotation("BopScene", &g.camera_from_object)?;
                }
                for d in &frame.detections {
                    let b = d.bbox;
                    prop_assert!(
                        [b.x1, b.y1, b.x2, b.y2].iter().all(|v| v.is_finite()),
                        "BopScene: a box is not finite: {b:?}"
                    );
                }
                if let Some(depth) = &frame.depth {
                    prop_assert!(depth.depth_m().iter().all(|d| d.is_finite() && *d >= 0.0));
                }
            }
            Ok(())
        },
    )??;
    Ok(())
}

/// The four files, one of them fuzzed.
fn bop_input() -> impl Strategy<Value = [Bytes; 4]> {
    (0usize..4).prop_flat_map(|k| {
        let seed = bop_texts()[k].as_bytes().to_vec();
        fuzzed(vec![seed]).prop_map(move |bytes| {
            let mut files = bop_texts().map(|t| Bytes(t.as_bytes().to_vec()));
            files[k] = bytes;
            files
        })
    })
}

/// Well-formed files of one image with odd values (poses from [`MATRICES`] and
/// [`TRANSLATIONS`], odd intrinsics, depth scales and boxes), and whether all are usable.
fn bop_odd_scene() -> impl Strategy<Value = ([Bytes; 4], bool)> {
    let focal = mostly_usable(vec![
        (500.0, true),
        (0.0, false),
        (-500.0, false),
        (1e39, false),
    ]);
    let centre = mostly_usable(vec![(2.0, true), (-3.0, true), (1e39, false)]);
    let depth_scale = mostly_usable(vec![
        (0.1, true),
        (1.0, true),
        (0.0, false),
        (-1.0, false),
        (1e300, false),
    ]);
    let bbox = mostly_usable(vec![
        ([0.0, 0.0, 2.0, 2.0], true),
        ([-1.0, -1.0, 0.0, 0.0], true),
        ([1.0, 0.5, 1e39, 2.0], false),
        ([-1e39, 0.0, 1.0, 1.0], false),
    ]);
    let obj_id = prop::sample::select(vec![1u64, 2, 0, 65_536, 4_294_967_295]);
    (
        (focal, centre, depth_scale),
        vec((odd_pose(), obj_id, bbox), 1..3),
    )
        .prop_map(|(((f, f_ok), (c, c_ok), (ds, ds_ok)), objects)| {
            let mut ok = f_ok && c_ok && ds_ok;
            let camera = format!(
                r#"{{"0": {{"cam_K": [{f:?}, 0, {c:?}, 0, {f:?}, 1.5, 0, 0, 1], "depth_scale": {ds:?}}}}}"#
            );
            let mut gt = Vec::new();
            let mut info = Vec::new();
            for ((r, t, pose_ok), id, (b, b_ok)) in &objects {
                ok &= *pose_ok && *b_ok;
                gt.push(format!(
                    r#"{{"cam_R_m2c": {r:?}, "cam_t_m2c": {t:?}, "obj_id": {id}}}"#
                ));
                info.push(format!(r#"{{"bbox_visib": {b:?}, "visib_fract": 0.5}}"#));
            }
            let files = [
                camera,
                format!(r#"{{"0": [{}]}}"#, gt.join(", ")),
                format!(r#"{{"0": [{}]}}"#, info.join(", ")),
                BOP_MODELS_INFO.to_string(),
            ]
            .map(|t| Bytes(t.into_bytes()));
            (files, ok)
        })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn bop_scene_returns_ok_or_err(files in bop_input()) {
        BOP_SCENE.with(|(_, scene)| check_bop(scene, &files, None))?;
    }

    #[test]
    fn bop_scene_rejects_odd_values((files, usable) in bop_odd_scene()) {
        BOP_SCENE.with(|(_, scene)| check_bop(scene, &files, Some(usable)))?;
    }
}

// ---------------------------------------------------------------------------------------
// The LUMBER layout.

const LUMBER_CAMERA: PinholeCamera = PinholeCamera {
    fx: 4.0,
    fy: 4.0,
    cx: 2.0,
    cy: 1.5,
    width: 4,
    height: 3,
};

const LUMBER_POSE: &str = r#"{"links": {"torso": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 2.5], [0, 0, 0, 1]],
 "left-hip": [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]]}}"#;

fn lumber_joints() -> String {
    let q: Vec<String> = (0..30)
        .map(|k| format!("{}", f64::from(k) * 0.01))
        .collect();
    format!(r#"{{"q_all": [{}]}}"#, q.join(", "))
}

/// The files of frame `000` that the fuzzing varies: pose, joints, seg.
fn lumber_files() -> [(&'static str, Vec<u8>); 3] {
    let values: Vec<u8> = (0..12).map(|k| k % 30).collect();
    [
        ("pose/000.json", LUMBER_POSE.as_bytes().to_vec()),
        ("joints/000.json", lumber_joints().into_bytes()),
        (
            "seg/000.npy",
            written("npy", |p| write_npy_u8(p, 4, 3, &values).unwrap()),
        ),
    ]
}

fn lumber_dir(root: &Path) {
    for sub in ["rgb", "depth", "joints", "pose", "seg"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    let rgb = RgbImage {
        width: 4,
        height: 3,
        rgb: vec![60; 36],
    };
    write_rgb_png(&root.join("rgb/000.png"), &rgb).unwrap();
    write_u16_png(&root.join("depth/000.png"), 4, 3, &[2500; 12]).unwrap();
}

/// The three files, one of them fuzzed.
fn lumber_input() -> impl Strategy<Value = [Bytes; 3]> {
    (0usize..3).prop_flat_map(|k| {
        let seed = lumber_files()[k].1.clone();
        fuzzed(vec![seed]).prop_map(move |bytes| {
            let mut files = lumber_files().map(|(_, b)| Bytes(b));
            files[k] = bytes;
            files
        })
    })
}

/// A well-formed pose file of links at odd poses, and whether all are usable.
fn lumber_odd_poses() -> impl Strategy<Value = (Bytes, bool)> {
    vec(odd_pose(), 1..3).prop_map(|poses| {
        let links: Vec<String> = poses
            .iter()
            .enumerate()
            .map(|(k, (r, t, _))| {
                // The first is the humanoid's torso, so that the folder is of its robot.
                let name = if k == 0 { "torso".to_string() } else { format!("link{k}") };
                format!(
                    r#""{name}": [[{:?}, {:?}, {:?}, {:?}], [{:?}, {:?}, {:?}, {:?}], [{:?}, {:?}, {:?}, {:?}], [0, 0, 0, 1]]"#,
                    r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2]
                )
            })
            .collect();
        let ok = poses.iter().all(|p| p.2);
        (Bytes(format!(r#"{{"links": {{{}}}}}"#, links.join(", ")).into_bytes()), ok)
    })
}

/// Writes the files into a LUMBER folder and reads frame 0; with `usable`, its link poses
/// must read exactly when every pose is usable.
fn check_lumber(files: &[Bytes; 3], usable: Option<bool>) -> Result<(), TestCaseError> {
    LUMBER.with(|(root, robot)| check_lumber_in(&root.0, robot, files, usable))
}

thread_local! {
    /// A test's folder, its images written once (each case writes the three files anew),
    /// and the humanoid; removed when the test's thread ends.
    static LUMBER: (Scratch, beliefscope::robot::Robot) = {
        let root = Scratch(scratch_path("lumber", "d"));
        lumber_dir(&root.0);
        (root, beliefscope::robot::humanoid().unwrap())
    };
}

fn check_lumber_in(
    root: &Path,
    robot: &beliefscope::robot::Robot,
    files: &[Bytes; 3],
    usable: Option<bool>,
) -> Result<(), TestCaseError> {
    let mut len = 4 * 1024; // the images
    for ((name, _), data) in lumber_files().iter().zip(files) {
        len += data.len();
        std::fs::write(root.join(name), data).unwrap();
    }
    let seq = LumberSequence::open(root, robot, LUMBER_CAMERA, 15.0).unwrap();
    bounded(
        "LumberSequence",
        len,
        PER_BYTE,
        || -> Result<(), TestCaseError> {
            if let Ok(q) = seq.joints(0) {
                prop_assert!(q.iter().all(|v| v.is_finite()));
            }
            let poses = seq.link_poses(0);
            if let Some(usable) = usable {
                prop_assert_eq!(poses.is_ok(), usable, "link_poses: {:?}", poses);
            }
            for p in poses.iter().flatten() {
                check_rotation("link_poses", &p.camera_from_object)?;
            }
            if let Ok(frame) = seq.frame(0) {
                let labels = frame.labels.as_ref().unwrap();
                prop_assert_eq!(labels.labels.len(), 12);
                for p in &frame.ground_truth {
                    check_rotation("frame", &p.camera_from_object)?;
                }
            }
            Ok(())
        },
    )?
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn lumber_returns_ok_or_err(files in lumber_input()) {
        check_lumber(&files, None)?;
    }

    #[test]
    fn lumber_rejects_odd_poses((pose, usable) in lumber_odd_poses()) {
        let mut files = lumber_files().map(|(_, b)| Bytes(b));
        files[0] = pose;
        check_lumber(&files, Some(usable))?;
    }
}

// ---------------------------------------------------------------------------------------
// The TOML tracker config.

/// Numbers for TOML: the odd ones, and the floats JSON lacks.
const ODD_TOML_NUMBERS: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1",
    "0.5",
    "1e-45",
    "1e39",
    "1e308",
    "-1e308",
    "4294967295",
    "9223372036854775807",
    "18446744073709551615",
    "nan",
    "+inf",
    "-inf",
];

fn config_seeds() -> Vec<Vec<u8>> {
    let mut seeds = vec![
        TrackerConfig::default().to_toml().into_bytes(),
        b"particles = 200\nresampling = \"systematic\"\n\n[rule]\nname = \"chpf\"\n\
          no_evidence_rate = 0.0\n\n[motion]\nkind = \"random_walk\"\n\
          translation_sigma_m = 0.005\nrotation_sigma_rad = 0.05\n\n[candidate]\n\
          depth_source = \"measured\"\n"
            .to_vec(),
        b"[motion]\nkind = \"constant_velocity\"\ndamping = 0.2\n[rbpf]\nviewpoints = 10\n\
          in_plane = 4\ncrop_px = 16\nsigma = 0.1\n"
            .to_vec(),
    ];
    for rule in beliefscope::filter::RuleConfig::all_defaults() {
        seeds.push(TrackerConfig::with_rule(rule).to_toml().into_bytes());
    }
    seeds
}

/// Known keys with odd values, and deep nesting.
fn config_claims() -> impl Strategy<Value = String> {
    let key = prop::sample::select(vec![
        "particles",
        "resampling",
        "rule.name",
        "rule.rate",
        "rule.beta",
        "rule.alpha_slow",
        "rule.max_temperature",
        "rule.period_frames",
        "motion.kind",
        "motion.damping",
        "motion.translation_sigma_m",
        "candidate.min_depth_m",
        "candidate.max_depth_m",
        "candidate.box_scale",
        "candidate.rotations",
        "rbpf.viewpoints",
        "rbpf.in_plane",
        "rbpf.crop_px",
        "rbpf.tolerance_m",
        "rbpf.sigma",
        "rbpf.pixel_sigma",
        "rbpf.blur",
        "rbpf.init_depth_spread_m",
    ]);
    let value = prop_oneof![
        prop::sample::select(vec![
            "nan",
            "inf",
            "-inf",
            "-1",
            "0",
            "1",
            "0.5",
            "1e308",
            "-0.0",
            "9223372036854775807",
            "18446744073709551615",
            "4294967296",
            "\"anneal\"",
            "\"e2e\"",
            "\"fixed\"",
            "\"constant_velocity\"",
            "\"uniform\"",
            "[]",
            "{}",
            "true",
            "1979-05-27",
        ])
        .prop_map(str::to_string),
        (1usize..3000).prop_map(|d| format!("{}1{}", "[".repeat(d), "]".repeat(d))),
        (1usize..3000).prop_map(|d| format!("{}{}", "{a = ".repeat(d), "}".repeat(d))),
    ];
    vec((key, value), 1..6).prop_map(|kv| {
        let mut text = String::new();
        for (k, v) in kv {
            match k.split_once('.') {
                Some((table, key)) => text.push_str(&format!("[{table}]\n{key} = {v}\n")),
                None => text.insert_str(0, &format!("{k} = {v}\n")),
            }
        }
        text
    })
}

fn check_config(text: &str) -> Result<(), TestCaseError> {
    let path = Path::new("<fuzz>");
    let parsed = bounded("TrackerConfig::parse", text.len(), PER_BYTE, || {
        TrackerConfig::parse(text, path)
    })?;
    if let Ok(config) = parsed {
        prop_assert!(config.validate().is_ok());
        let again = TrackerConfig::parse(&config.to_toml(), path);
        prop_assert!(
            again.as_ref().is_ok_and(|c| *c == config),
            "the config does not survive to_toml: {config:?} → {again:?}"
        );
    }
    // Through the file too.
    with_file("toml", text.as_bytes(), |p| {
        bounded("TrackerConfig::load", text.len(), PER_BYTE, || {
            TrackerConfig::load(p)
        })
        .map(|_| ())
    })
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn config_returns_ok_or_err(bytes in fuzzed_with(config_seeds(), ODD_TOML_NUMBERS)) {
        check_config(&String::from_utf8_lossy(&bytes))?;
    }

    #[test]
    fn config_rejects_odd_values(text in config_claims()) {
        check_config(&text)?;
    }

    #[test]
    fn config_rejects_each_odd_number(
        (seed, edit) in (prop::sample::select(config_seeds()), value_edit(ODD_TOML_NUMBERS))
    ) {
        check_config(&String::from_utf8_lossy(&apply(&seed, &[edit])))?;
    }
}

// ---------------------------------------------------------------------------------------
// Regressions: the inputs the fuzzing found, each with what it used to do.

/// Runs a reader on `bytes` written to a scratch `*.{ext}` file, within the heap bound of
/// [`PER_BYTE`] (or `per_byte`), and returns its error message.
fn error_of<T: std::fmt::Debug, E: std::fmt::Display>(
    ext: &'static str,
    bytes: &[u8],
    per_byte: usize,
    read: impl FnOnce(&Path) -> Result<T, E>,
) -> String {
    with_file(ext, bytes, |path| {
        bounded(ext, bytes.len(), per_byte, || read(path))
            .unwrap()
            .expect_err("the input must be rejected")
            .to_string()
    })
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for p in parts {
        assert!(message.contains(p), "`{p}` not in: {message}");
    }
}

/// A PLY header over a body.
fn ply(header: &str, body: &[u8]) -> Vec<u8> {
    let mut b = format!("ply\nformat ascii 1.0\n{header}end_header\n").into_bytes();
    b.extend(body);
    b
}

const PLY_XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

#[test]
fn ply_list_counts_past_the_body_are_errors() {
    // Used to reserve the claimed count before reading it: 4·10^18 bytes for 10^18 corners
    // of an ASCII list, 16 GiB for 4294967295 of a binary `uint` one (both abort).
    let header = format!(
        "element vertex 3\n{PLY_XYZ}element face 1\nproperty list double int vertex_indices\n"
    );
    let e = error_of(
        "ply",
        &ply(&header, b"0 0 0 1 0 0 0 1 0\n1e18 0 1 2\n"),
        PER_BYTE,
        |p| load_ply(p, 1.0),
    );
    assert_mentions(&e, &["vertex_indices", "1000000000000000000 items"]);
    let mut binary = b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nelement face 1\n\
        property list uint int vertex_indices\nend_header\n"
        .to_vec();
    binary.extend(u32::MAX.to_le_bytes());
    let e = error_of("ply", &binary, PER_BYTE, |p| load_ply(p, 1.0));
    assert_mentions(&e, &["4294967295 items"]);
}

#[test]
fn ply_entries_without_bytes_are_errors() {
    // A vertex element without properties takes no bytes: used to push 4294967295
    // vertices (48 GiB) from a 90-byte file.
    let bytes = ply("element vertex 4294967295\nelement face 0\n", b"");
    let e = error_of("ply", &bytes, PER_BYTE, |p| load_ply(p, 1.0));
    assert_mentions(&e, &["4294967295 vertex", "0 bytes"]);
}

#[test]
fn ply_negative_face_indices_are_errors() {
    // Used to read `-1` as vertex 0 (a float cast saturates), a valid-looking face.
    let header = format!(
        "element vertex 3\n{PLY_XYZ}element face 1\nproperty list uchar int vertex_indices\n"
    );
    let e = error_of(
        "ply",
        &ply(&header, b"0 0 0 1 0 0 0 1 0\n3 -1 1 2\n"),
        PER_BYTE,
        |p| load_ply(p, 1.0),
    );
    assert_mentions(&e, &["-1, not a vertex index"]);
}

#[test]
fn obj_material_libraries_are_not_read() {
    // Used to read `/dev/zero` as a material library, without end.
    let bytes = b"mtllib /dev/zero\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let mesh = with_file("obj", bytes, |p| {
        bounded("load_obj", bytes.len(), PER_BYTE, || load_obj(p)).unwrap()
    })
    .unwrap();
    assert_eq!(mesh.triangles, vec![[0, 1, 2]]);
}

#[test]
fn obj_indices_out_of_range_are_errors() {
    // A relative index reaching before the first texture coordinate used to wrap to a huge
    // one in tobj and panic there ("attempt to multiply with overflow"); one reaching just
    // before the first normal wrapped to tobj's "missing" marker and was dropped silently.
    let e = error_of(
        "obj",
        b"vt 0.5 0.5\nv 0 0 0\nf 1/-3/1 0/-3/0 0/-3/0\nv 0 0 0",
        PER_BYTE,
        load_obj,
    );
    assert_mentions(&e, &["line 3: texture coordinate index -3"]);
    let e = error_of(
        "obj",
        b"vn 0 0 1\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//-2 2//-2 3//-2\n",
        PER_BYTE,
        load_obj,
    );
    assert_mentions(&e, &["line 5: normal index -2"]);
}

#[test]
fn npy_shapes_past_u32_products_are_errors() {
    // Used to panic ("attempt to multiply with overflow" in `w * h`), and in a release
    // build to wrap to 0 and accept 0 bytes as a 65536 × 65536 image.
    let header = "{'descr': '|u1', 'fortran_order': False, 'shape': (65536, 65536), }\n";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.bytes());
    let e = error_of("npy", &bytes, PER_BYTE, read_npy_u8);
    assert_mentions(&e, &["0 bytes of data for shape (65536, 65536)"]);
}

#[test]
fn mat_sizes_past_the_file_are_errors() {
    // A dimension of 65536 × 65536 used to panic in the `matfile` crate ("attempt to
    // multiply with overflow"), and so did a tag size of 0xFFFFFFFF (rounding it up to 8).
    let e = error_of(
        "mat",
        &meta_vars(2, Some((0, vec![65_536, 65_536]))),
        MAT_PER_BYTE,
        read_meta,
    );
    assert_mentions(&e, &["`cls_indexes` is 65536×65536, but holds 2 values"]);
    let mut bytes = meta_vars(1, None)[..128].to_vec();
    bytes.extend(14u32.to_le_bytes());
    bytes.extend(u32::MAX.to_le_bytes());
    let e = error_of("mat", &bytes, MAT_PER_BYTE, read_meta);
    assert_mentions(&e, &["declares 4294967295 bytes"]);
}

#[test]
fn mat_poses_that_are_not_rigid_are_errors() {
    // Used to be read: a shear of determinant 1 as some rotation, a translation of 1e39
    // (finite in f64) as infinity, a focal length of 1e39 as an infinite one.
    let mut vars = meta_values(1);
    vars[3].2 = vec![1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
    let e = error_of("mat", &mat_file(&vars), MAT_PER_BYTE, read_meta);
    assert_mentions(&e, &["pose 0 (class 1) is not rigid"]);
    let mut vars = meta_values(1);
    vars[3].2[11] = 1e39;
    let e = error_of("mat", &mat_file(&vars), MAT_PER_BYTE, read_meta);
    assert_mentions(&e, &["pose 0 (class 1) is not finite"]);
    let mut vars = meta_values(1);
    vars[2].2[0] = 1e39;
    let e = error_of("mat", &mat_file(&vars), MAT_PER_BYTE, read_meta);
    assert_mentions(&e, &["`intrinsic_matrix`", "not finite"]);
}

#[test]
fn png_sizes_past_the_file_are_errors() {
    // A 57-byte PNG claiming 65535 × 65535 RGBA pixels of 16 bits used to allocate its
    // 34 GB image before reading any pixel data.
    let bytes = forged_png(65_535, 65_535, 16, 6, 0, &[]);
    let e = error_of("png", &bytes, PNG_PER_BYTE, |p| load_rgb_png(p, None));
    assert_mentions(&e, &["65535×65535", "more than a file of"]);
}

/// A glTF document from the default one with `edit` applied to its JSON text.
fn gltf_text(edit: impl FnOnce(&mut GltfDoc)) -> Vec<u8> {
    let mut doc = GltfDoc::default();
    edit(&mut doc);
    doc.json(false).into_bytes()
}

#[test]
fn gltf_node_cycles_and_shared_children_are_errors() {
    // Used to walk a cycle without end (the node stack grew until memory ran out), and a
    // shared child once per path to it (2^n times for n levels of two).
    let e = error_of(
        "gltf",
        &gltf_text(|d| d.children = [vec![0], vec![], vec![]]),
        PER_BYTE,
        load_gltf,
    );
    assert_mentions(&e, &["node 0 is reached twice"]);
    let e = error_of(
        "gltf",
        &gltf_text(|d| d.children = [vec![1, 2], vec![2], vec![]]),
        PER_BYTE,
        load_gltf,
    );
    assert_mentions(&e, &["node 2 is reached twice"]);
}

#[test]
fn gltf_accessors_that_do_not_fit_are_errors() {
    // Each used to panic in the gltf crate: a float index accessor (`unreachable!`, in
    // release builds too), VEC2 positions and a 4-byte stride (debug assertions), a count
    // of 0 (`count - 1`), a count past the view (`stride * (count - 1)` overflows), and a
    // POSITION accessor that does not exist (its validation indexes it unchecked).
    let cases: [(Vec<u8>, &str); 6] = [
        (
            gltf_text(|d| d.index_component = 5126),
            "the index accessor 1 holds Scalar of F32",
        ),
        (
            gltf_text(|d| d.position_type = "VEC2"),
            "the POSITION accessor 0 holds Vec2",
        ),
        (gltf_text(|d| d.stride = Some(4)), "stride of 4 bytes"),
        (gltf_text(|d| d.position_count = 0), "has no elements"),
        (
            gltf_text(|d| d.position_count = 1 << 62),
            "do not fit in buffer view 0",
        ),
        (
            GltfDoc::default()
                .json(false)
                .replace("\"accessors\"", "\"acc0ssors\"")
                .into_bytes(),
            "accessor 0, but there are 0",
        ),
    ];
    for (bytes, part) in cases {
        let e = error_of("gltf", &bytes, PER_BYTE, load_gltf);
        assert_mentions(&e, &[part]);
    }
}

#[test]
fn gltf_sparse_accessors_without_a_view_are_bounded() {
    // Used to read 2^32 zero positions (48 GiB) that no byte of the file holds.
    let doc = GltfDoc {
        position_count: 1 << 32,
        sparse: Some(1),
        ..GltfDoc::default()
    };
    // The POSITION accessor without its view: all zeros but the one sparse element.
    let text = doc
        .json(false)
        .replacen(r#""bufferView": 0, "byteOffset": 0, "#, "", 1);
    let e = error_of("gltf", text.as_bytes(), PER_BYTE, load_gltf);
    assert_mentions(&e, &["no buffer view and claims 4294967296 elements"]);
}

#[test]
fn glb_lengths_past_the_file_are_errors() {
    // A GLB length under 12 used to panic ("attempt to subtract with overflow"); one of
    // 0xFFFFFFFF made the gltf crate allocate 4 GiB before reading.
    for length in [0u32, u32::MAX] {
        let mut bytes = GltfDoc::default().glb();
        bytes[8..12].copy_from_slice(&length.to_le_bytes());
        let e = error_of("glb", &bytes, PER_BYTE, load_gltf);
        assert_mentions(&e, &[&format!("declares {length} bytes")]);
    }
}

#[test]
fn gltf_buffers_must_be_regular_files() {
    // Used to read `/dev/zero` as a buffer until memory ran out.
    let e = error_of(
        "gltf",
        &gltf_text(|d| d.uri = Some("/dev/zero")),
        PER_BYTE,
        load_gltf,
    );
    assert_mentions(&e, &["/dev/zero", "regular file"]);
}

/// Frame 0's error for a BOP scene with `files` (`None` keeps the default file).
fn bop_error(camera: Option<&str>, gt: Option<&str>, info: Option<&str>) -> String {
    let root = Scratch(scratch_path("bop", "d"));
    let scene = bop_scene(&root.0);
    for (name, text, default) in [
        ("scene_camera.json", camera, BOP_CAMERA),
        ("scene_gt.json", gt, BOP_GT),
        ("scene_gt_info.json", info, BOP_GT_INFO),
    ] {
        std::fs::write(scene.join(name), text.unwrap_or(default)).unwrap();
    }
    let seq = BopScene::open(&scene, None).unwrap();
    seq.frame(0)
        .expect_err("frame 0 must be rejected")
        .to_string()
}

#[test]
fn bop_values_past_f32_or_not_rigid_are_errors() {
    // Each used to give frame 0 as read: a principal point of 1e39 (infinite in the f32
    // camera), a focal length of 0, a shear of determinant 1 as a rotation, and a box
    // 1e39 wide.
    let camera = |k: &str| format!(r#"{{"0": {{"cam_K": {k}, "depth_scale": 0.1}}}}"#);
    let e = bop_error(
        Some(&camera("[500, 0, 1e39, 0, 500, 1.5, 0, 0, 1]")),
        None,
        None,
    );
    assert_mentions(&e, &["scene_camera.json", "image 0", "focal lengths"]);
    let e = bop_error(Some(&camera("[0, 0, 2, 0, 500, 1.5, 0, 0, 1]")), None, None);
    assert_mentions(&e, &["scene_camera.json", "focal lengths 0 and 500"]);
    let gt = r#"{"0": [{"cam_R_m2c": [1, 1, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 800], "obj_id": 1}]}"#;
    let e = bop_error(None, Some(gt), None);
    assert_mentions(
        &e,
        &["scene_gt.json", "image 0, object 0: pose is not rigid"],
    );
    let info = r#"{"0": [{"bbox_visib": [0, 0, 1e39, 2], "visib_fract": 0.5}]}"#;
    let e = bop_error(None, None, Some(info));
    assert_mentions(&e, &["scene_gt_info.json", "bbox_visib"]);
}

#[test]
fn lumber_link_poses_that_are_not_rigid_are_errors() {
    // Unit columns 45° apart (determinant 0.71) used to pass the scale check and be read
    // as some rotation; two equal columns (determinant 0) too.
    for rows in [
        "[[1, 0.7071, 0, 0], [0, 0.7071, 0, 0], [0, 0, 1, 0.8], [0, 0, 0, 1]]",
        "[[1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0.8], [0, 0, 0, 1]]",
    ] {
        let root = Scratch(scratch_path("lumber", "d"));
        lumber_dir(&root.0);
        for (name, data) in lumber_files() {
            std::fs::write(root.0.join(name), data).unwrap();
        }
        let pose = format!(r#"{{"links": {{"torso": {rows}}}}}"#);
        std::fs::write(root.0.join("pose/000.json"), pose).unwrap();
        let robot = beliefscope::robot::humanoid().unwrap();
        let seq = LumberSequence::open(&root.0, &robot, LUMBER_CAMERA, 15.0).unwrap();
        let e = seq.link_poses(0).expect_err("not rigid").to_string();
        assert_mentions(&e, &["pose/000.json", "link `torso`: pose is not rigid"]);
    }
}

#[test]
fn config_nan_in_rbpf_is_an_error() {
    // Used to be accepted (the `rbpf` table was not validated): NaN would reach every
    // particle's spread, and the config did not survive `to_toml` (NaN ≠ NaN).
    for (text, key) in [
        ("[rbpf]\nsigma = nan\n", "rbpf.sigma"),
        (
            "[rbpf]\ninit_pixel_spread = inf\n",
            "rbpf.init_pixel_spread",
        ),
        ("[rbpf]\nblur = 1.5\n", "rbpf.blur"),
    ] {
        let e = TrackerConfig::parse(text, Path::new("t.toml"))
            .expect_err(text)
            .to_string();
        assert_mentions(&e, &["t.toml", &format!("`{key}`")]);
    }
}
