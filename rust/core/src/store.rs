//! Arrays that are either owned or views into a shared buffer: a graph file read into one
//! aligned buffer ([`Buffer::read`]) lends its large arrays (channels, rotations,
//! trajectories, candidates) to the graph it loads without copying them again.
//!
//! The file is read, not mapped: a running show must not depend on the file staying as it
//! was (a map dies of SIGBUS when the file is truncated under it, and reads whatever is
//! written over it in place), so a graph owns its bytes from the moment it is loaded.

use std::fmt;
use std::fs::File;
use std::io;
use std::ops::Deref;
use std::path::Path;
use std::sync::Arc;

use bytemuck::Pod;
use rayon::prelude::*;

/// Bytes shared by the arrays that view them, 16-byte aligned so any section can be viewed
/// in place.
pub struct Buffer(Vec<u128>, usize);

/// Bytes read by each worker at a time: large enough to stream, small enough to spread.
const READ_PIECE: usize = 8 << 20;

impl Buffer {
    /// The regular file at `path`, read whole on every core. Anything that is not a regular
    /// file (a FIFO, a device, a directory) is refused before it is opened, so nothing can
    /// block on it; a file that shrinks while it is read is an error, not short data.
    ///
    /// # Errors
    /// The I/O error, naming what the path is when it is not a regular file.
    pub fn read(path: &Path) -> io::Result<Buffer> {
        let kind = std::fs::metadata(path)?.file_type();
        if !kind.is_file() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("not a regular file ({})", describe(kind)),
            ));
        }
        let file = open_nonblocking(path)?;
        // Checked again on the open file: the path may have been replaced in between.
        let meta = file.metadata()?;
        if !meta.is_file() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("not a regular file ({})", describe(meta.file_type())),
            ));
        }
        let len = usize::try_from(meta.len())
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "too large to load"))?;
        if len == 0 {
            // Files of /proc say 0 and hold more: read them as a stream.
            return Ok(Buffer::copy_of(&std::fs::read(path)?));
        }
        let mut words = vec![0u128; len.div_ceil(16)];
        let bytes = &mut bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..len];
        bytes
            .par_chunks_mut(READ_PIECE)
            .enumerate()
            .try_for_each(|(i, piece)| read_exact_at(&file, piece, (i * READ_PIECE) as u64))?;
        Ok(Buffer(words, len))
    }

    /// A copy of `bytes`, aligned for in-place views.
    #[must_use]
    pub fn copy_of(bytes: &[u8]) -> Buffer {
        let mut words = vec![0u128; bytes.len().div_ceil(16)];
        bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Buffer(words, bytes.len())
    }

    /// The bytes.
    #[must_use]
    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u128, u8>(&self.0)[..self.1]
    }
}

fn describe(kind: std::fs::FileType) -> &'static str {
    if kind.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_fifo() {
            return "a FIFO";
        }
        if kind.is_socket() {
            return "a socket";
        }
        if kind.is_char_device() || kind.is_block_device() {
            return "a device";
        }
    }
    "not a file"
}

/// Open for reading without blocking: were the path swapped for a FIFO after the check, the
/// open would otherwise wait for a writer forever.
fn open_nonblocking(path: &Path) -> io::Result<File> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // O_NONBLOCK: 0o4000 on Linux and the BSDs alike.
        options.custom_flags(0o4000);
    }
    options.open(path)
}

/// `buf.len()` bytes of `file` from `offset`, or an error if the file ends first.
fn read_exact_at(file: &File, mut buf: &mut [u8], mut offset: u64) -> io::Result<()> {
    while !buf.is_empty() {
        #[cfg(unix)]
        let n = std::os::unix::fs::FileExt::read_at(file, buf, offset);
        #[cfg(windows)]
        let n = std::os::windows::fs::FileExt::seek_read(file, buf, offset);
        match n {
            Ok(0) => {
                return Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "the file shrank while it was being read",
                ));
            }
            Ok(n) => {
                buf = &mut buf[n..];
                offset += n as u64;
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// An array of `T`: owned, or a view of a [`Buffer`].
pub struct Shared<T: Pod>(Repr<T>);

enum Repr<T: Pod> {
    Owned(Vec<T>),
    /// `len` values of `T` from byte `start` of the buffer, checked aligned and in range
    /// when made.
    View {
        buffer: Arc<Buffer>,
        start: usize,
        len: usize,
    },
}

impl<T: Pod> Shared<T> {
    /// A view of `len` values from byte `start` of `buffer`, or `None` if they are outside
    /// it or not aligned for `T`.
    #[must_use]
    pub fn view(buffer: &Arc<Buffer>, start: usize, len: usize) -> Option<Shared<T>> {
        let end = len
            .checked_mul(size_of::<T>())
            .and_then(|b| b.checked_add(start))?;
        let bytes = buffer.bytes().get(start..end)?;
        bytemuck::try_cast_slice::<u8, T>(bytes).ok()?;
        Some(Shared(Repr::View {
            buffer: Arc::clone(buffer),
            start,
            len,
        }))
    }

    /// The values, made owned first if they were a view (copied once).
    pub fn make_mut(&mut self) -> &mut Vec<T> {
        if let Repr::View { .. } = self.0 {
            self.0 = Repr::Owned(self.to_vec());
        }
        match &mut self.0 {
            Repr::Owned(v) => v,
            Repr::View { .. } => unreachable!("made owned above"),
        }
    }

    /// Whether the values are a view of a buffer (not copied).
    #[must_use]
    pub fn is_view(&self) -> bool {
        matches!(self.0, Repr::View { .. })
    }
}

impl<T: Pod> Deref for Shared<T> {
    type Target = [T];

    fn deref(&self) -> &[T] {
        match &self.0 {
            Repr::Owned(v) => v,
            Repr::View { buffer, start, len } => {
                // Checked in range and aligned when the view was made.
                bytemuck::cast_slice(&buffer.bytes()[*start..*start + *len * size_of::<T>()])
            }
        }
    }
}

impl<T: Pod> From<Vec<T>> for Shared<T> {
    fn from(v: Vec<T>) -> Self {
        Shared(Repr::Owned(v))
    }
}

impl<T: Pod> FromIterator<T> for Shared<T> {
    fn from_iter<I: IntoIterator<Item = T>>(iter: I) -> Self {
        Shared(Repr::Owned(iter.into_iter().collect()))
    }
}

impl<'a, T: Pod> IntoIterator for &'a Shared<T> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl<T: Pod> Default for Shared<T> {
    fn default() -> Self {
        Shared(Repr::Owned(Vec::new()))
    }
}

impl<T: Pod> Clone for Shared<T> {
    fn clone(&self) -> Self {
        Shared(match &self.0 {
            Repr::Owned(v) => Repr::Owned(v.clone()),
            Repr::View { buffer, start, len } => Repr::View {
                buffer: Arc::clone(buffer),
                start: *start,
                len: *len,
            },
        })
    }
}

impl<T: Pod + PartialEq> PartialEq for Shared<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T: Pod + fmt::Debug> fmt::Debug for Shared<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

/// The index of the first value that is `bad`, checked on every core in long runs (a
/// whole loaded section is checked this way on load, so it must go at memory speed).
pub fn first_where<T: Sync>(values: &[T], bad: impl Fn(&T) -> bool + Sync) -> Option<usize> {
    const RUN: usize = 1 << 16;
    let (run, values_run) = values
        .par_chunks(RUN)
        .enumerate()
        // A fold, not `any`: without the early exit the check vectorises, and a run is short.
        .find_first(|(_, c)| c.iter().fold(false, |found, v| found | bad(v)))?;
    values_run.iter().position(&bad).map(|k| run * RUN + k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_reads_the_buffer_and_refuses_what_is_outside_or_misaligned() {
        let values: Vec<f64> = (0..10).map(f64::from).collect();
        let buffer = Arc::new(Buffer::copy_of(bytemuck::cast_slice(&values)));
        let v = Shared::<f64>::view(&buffer, 16, 3).unwrap();
        assert_eq!(&*v, &[2.0, 3.0, 4.0]);
        assert!(v.is_view());
        assert!(Shared::<f64>::view(&buffer, 4, 1).is_none(), "misaligned");
        assert!(
            Shared::<f64>::view(&buffer, 8, 10).is_none(),
            "past the end"
        );
        assert!(
            Shared::<f64>::view(&buffer, 0, usize::MAX).is_none(),
            "overflows"
        );
        let mut owned = v.clone();
        owned.make_mut().push(9.5);
        assert_eq!(&*owned, &[2.0, 3.0, 4.0, 9.5]);
        assert!(!owned.is_view());
        assert_eq!(&*v, &[2.0, 3.0, 4.0], "the view is untouched");
    }

    #[test]
    fn the_first_bad_value_is_found_in_any_run() {
        let mut v = vec![1.0f32; 300_000];
        assert_eq!(first_where(&v, |x| !x.is_finite()), None);
        v[250_001] = f32::NAN;
        v[140_000] = f32::INFINITY;
        assert_eq!(first_where(&v, |x| !x.is_finite()), Some(140_000));
        assert_eq!(first_where(&v[..0], |x| !x.is_finite()), None);
    }

    #[test]
    fn a_read_file_is_its_bytes_and_owns_them() {
        let dir = std::env::temp_dir().join(format!("duet-store-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("words");
        let words: Vec<u32> = (0..1000).collect();
        std::fs::write(&path, bytemuck::cast_slice::<u32, u8>(&words)).unwrap();
        let buffer = Arc::new(Buffer::read(&path).unwrap());
        let v = Shared::<u32>::view(&buffer, 400, 10).unwrap();
        assert_eq!(&*v, &words[100..110]);
        // Truncated and overwritten in place: what was read stays as it was.
        std::fs::write(&path, b"").unwrap();
        assert_eq!(&*v, &words[100..110]);
        drop((v, buffer));
        let err = Buffer::read(&dir).err().unwrap();
        assert!(err.to_string().contains("a directory"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
