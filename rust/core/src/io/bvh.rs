//! BVH reading and writing.
//!
//! The reader tokenizes on any whitespace (spaces, tabs, CR, LF, mixed), keeps joint names
//! verbatim (everything after `ROOT`/`JOINT` to the end of the line), accepts 0 to 6 channels
//! per joint, and reads MOTION as one flat stream of `Frames x channels` numbers. Every error
//! names the source, the line and what was expected. Nesting is handled with an explicit
//! stack, so hostile input cannot overflow the call stack.

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;
use rayon::prelude::*;

use crate::body::motion::Motion;
use crate::body::skeleton::{Channel, EndSite, Joint, Skeleton};
use crate::error::{BvhError, CoreError};

/// Below this many bytes of MOTION data, parsing on one thread is faster than splitting.
const PARALLEL_MIN_BYTES: usize = 512 * 1024;

#[inline]
fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c)
}

/// 1-based line of byte offset `at`; CR, LF and CRLF each end a line.
fn line_of(src: &[u8], at: usize) -> usize {
    let at = at.min(src.len());
    let mut line = 1;
    let mut i = 0;
    while i < at {
        match src[i] {
            b'\n' => line += 1,
            b'\r' if src.get(i + 1) != Some(&b'\n') => line += 1,
            _ => {}
        }
        i += 1;
    }
    line
}

/// A token shown in a message: escaped and cut to a readable length.
fn show(tok: &[u8]) -> String {
    let s = String::from_utf8_lossy(&tok[..tok.len().min(40)]);
    let mut out: String = s.escape_debug().collect();
    if tok.len() > 40 {
        out.push_str("...");
    }
    format!("'{out}'")
}

struct Parser<'a> {
    src: &'a [u8],
    pos: usize,
    name: &'a str,
    /// Joint names so far, to refuse a second of one in constant time.
    joint_names: std::collections::HashSet<&'a str>,
}

impl<'a> Parser<'a> {
    fn err(&self, at: usize, message: impl Into<String>) -> BvhError {
        BvhError {
            source_name: self.name.to_string(),
            line: line_of(self.src, at),
            message: message.into(),
        }
    }

    fn skip_ws(&mut self) {
        while self.pos < self.src.len() && is_ws(self.src[self.pos]) {
            self.pos += 1;
        }
    }

    /// The next whitespace-delimited token and its offset, or `None` at end of input.
    fn token(&mut self) -> Option<(usize, &'a [u8])> {
        self.skip_ws();
        let start = self.pos;
        while self.pos < self.src.len() && !is_ws(self.src[self.pos]) {
            self.pos += 1;
        }
        (self.pos > start).then(|| (start, &self.src[start..self.pos]))
    }

    fn expect_token(&mut self, what: &str) -> Result<(usize, &'a [u8]), BvhError> {
        match self.token() {
            Some(t) => Ok(t),
            None => Err(self.err(self.pos, format!("unexpected end of file: expected {what}"))),
        }
    }

    fn expect_word(&mut self, word: &str) -> Result<(), BvhError> {
        let (at, tok) = self.expect_token(&format!("'{word}'"))?;
        if tok == word.as_bytes() {
            Ok(())
        } else {
            Err(self.err(at, format!("expected '{word}', found {}", show(tok))))
        }
    }

    /// `Label:` as one token, or `Label` followed by `:`.
    fn expect_label(&mut self, label: &str, context: &str) -> Result<(), BvhError> {
        let (at, tok) = self.expect_token(&format!("'{label}:' {context}"))?;
        if tok.len() == label.len() + 1 && tok.starts_with(label.as_bytes()) && tok.ends_with(b":")
        {
            return Ok(());
        }
        if tok == label.as_bytes() {
            let (at2, colon) = self.expect_token("':'")?;
            if colon == b":" {
                return Ok(());
            }
            return Err(self.err(
                at2,
                format!("expected ':' after '{label}', found {}", show(colon)),
            ));
        }
        Err(self.err(
            at,
            format!("expected '{label}:' {context}, found {}", show(tok)),
        ))
    }

    fn number(&mut self, what: &str) -> Result<f64, BvhError> {
        let (at, tok) = self.expect_token(what)?;
        match fast_float2::parse::<f64, _>(tok) {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.err(
                at,
                format!("expected a finite number for {what}, found {}", show(tok)),
            )),
            Err(_) => Err(self.err(
                at,
                format!("expected a number for {what}, found {}", show(tok)),
            )),
        }
    }

    fn integer(&mut self, what: &str) -> Result<usize, BvhError> {
        let (at, tok) = self.expect_token(what)?;
        std::str::from_utf8(tok)
            .ok()
            .and_then(|s| s.parse::<usize>().ok())
            .ok_or_else(|| {
                self.err(
                    at,
                    format!(
                        "expected a non-negative integer for {what}, found {}",
                        show(tok)
                    ),
                )
            })
    }

    /// The rest of the current line after a ROOT/JOINT keyword, trimmed; a trailing `{` token
    /// on the same line is split off (`JOINT Spine {`). Returns `(offset, name, had_brace)`.
    fn joint_name(&mut self) -> (usize, &'a [u8], bool) {
        let start = self.pos;
        while self.pos < self.src.len() && !matches!(self.src[self.pos], b'\n' | b'\r') {
            self.pos += 1;
        }
        let mut line = &self.src[start..self.pos];
        while let [first, rest @ ..] = line {
            if is_ws(*first) { line = rest } else { break }
        }
        while let [rest @ .., last] = line {
            if is_ws(*last) { line = rest } else { break }
        }
        let mut brace = false;
        if line == b"{" {
            line = &[];
            brace = true;
        } else if line.len() >= 2 && line.ends_with(b"{") && is_ws(line[line.len() - 2]) {
            line = &line[..line.len() - 1];
            while let [rest @ .., last] = line {
                if is_ws(*last) { line = rest } else { break }
            }
            brace = true;
        }
        (start, line, brace)
    }
}

struct Open {
    joint: usize,
    has_offset: bool,
    has_channels: bool,
}

#[allow(
    clippy::too_many_lines,
    reason = "one pass over the HIERARCHY grammar reads best as one function"
)]
fn parse_hierarchy(p: &mut Parser<'_>) -> Result<Skeleton, BvhError> {
    if p.src.starts_with(b"\xEF\xBB\xBF") {
        p.pos = 3;
    }
    match p.token() {
        None => return Err(p.err(p.pos, "empty file: expected 'HIERARCHY'")),
        Some((_, b"HIERARCHY")) => {}
        Some((at, tok)) => {
            return Err(p.err(
                at,
                format!(
                    "expected 'HIERARCHY' at the start of a BVH file, found {}",
                    show(tok)
                ),
            ));
        }
    }
    let mut sk = Skeleton::default();
    let mut stack: Vec<Open> = Vec::new();
    loop {
        let Some((at, tok)) = p.token() else {
            let what = match stack.last() {
                Some(o) => format!("'}}' to close joint '{}'", sk.joints[o.joint].name),
                None if sk.joints.is_empty() => "'ROOT'".to_string(),
                None => "'MOTION'".to_string(),
            };
            return Err(p.err(p.pos, format!("unexpected end of file: expected {what}")));
        };
        let Some(open) = stack.last_mut() else {
            // Top level: ROOT or MOTION.
            match tok {
                b"ROOT" => {}
                b"MOTION" if !sk.joints.is_empty() => break,
                b"MOTION" => {
                    return Err(p.err(
                        at,
                        "expected 'ROOT' before 'MOTION': the hierarchy has no joints",
                    ));
                }
                _ => {
                    let expected = if sk.joints.is_empty() {
                        "'ROOT'"
                    } else {
                        "'ROOT' or 'MOTION'"
                    };
                    return Err(p.err(at, format!("expected {expected}, found {}", show(tok))));
                }
            }
            open_joint(p, &mut sk, &mut stack, None, at, "ROOT")?;
            continue;
        };
        let jname = sk.joints[open.joint].name.clone();
        match tok {
            b"OFFSET" => {
                if open.has_offset {
                    return Err(p.err(at, format!("second OFFSET in joint '{jname}'")));
                }
                open.has_offset = true;
                let j = open.joint;
                let what = format!("OFFSET of joint '{jname}'");
                let o = DVec3::new(p.number(&what)?, p.number(&what)?, p.number(&what)?);
                sk.joints[j].offset = o;
            }
            b"CHANNELS" => {
                if open.has_channels {
                    return Err(p.err(at, format!("second CHANNELS in joint '{jname}'")));
                }
                open.has_channels = true;
                let j = open.joint;
                let n = p.integer(&format!("the channel count of joint '{jname}'"))?;
                if n > 6 {
                    return Err(p.err(
                        at,
                        format!("joint '{jname}' has {n} channels: expected 0 to 6"),
                    ));
                }
                let mut chans = Vec::with_capacity(n);
                for _ in 0..n {
                    let (cat, ctok) =
                        p.expect_token(&format!("a channel name of joint '{jname}'"))?;
                    let c = std::str::from_utf8(ctok)
                        .ok()
                        .and_then(Channel::from_name)
                        .ok_or_else(|| {
                            p.err(cat, format!(
                            "expected a channel name (Xposition, Yposition, Zposition, Xrotation, \
                             Yrotation, Zrotation) in joint '{jname}', found {}", show(ctok)))
                        })?;
                    if chans.contains(&c) {
                        return Err(p.err(
                            cat,
                            format!("channel {} appears twice in joint '{jname}'", c.name()),
                        ));
                    }
                    chans.push(c);
                }
                sk.joints[j].channels = chans;
            }
            b"JOINT" => {
                let parent = Some(open.joint);
                open_joint(p, &mut sk, &mut stack, parent, at, "JOINT")?;
            }
            b"End" => {
                let parent = open.joint;
                p.expect_word("Site").map_err(|e| BvhError {
                    message: format!("{} (after 'End' in joint '{jname}')", e.message),
                    ..e
                })?;
                p.expect_word("{")?;
                p.expect_word("OFFSET")?;
                let what = format!("End Site OFFSET of joint '{jname}'");
                let o = DVec3::new(p.number(&what)?, p.number(&what)?, p.number(&what)?);
                let (cat, ctok) = p.expect_token("'}' to close the End Site")?;
                if ctok != b"}" {
                    return Err(p.err(
                        cat,
                        format!(
                            "expected '}}' to close the End Site of joint '{jname}', found {}",
                            show(ctok)
                        ),
                    ));
                }
                sk.end_sites.push(EndSite { parent, offset: o });
            }
            b"}" => {
                if !open.has_offset {
                    return Err(p.err(at, format!("joint '{jname}' has no OFFSET")));
                }
                stack.pop();
            }
            _ => {
                return Err(p.err(at, format!(
                    "unknown keyword {} in joint '{jname}': expected OFFSET, CHANNELS, JOINT, End Site or '}}'",
                    show(tok)
                )));
            }
        }
    }
    Ok(sk)
}

fn open_joint(
    p: &mut Parser<'_>,
    sk: &mut Skeleton,
    stack: &mut Vec<Open>,
    parent: Option<usize>,
    at: usize,
    keyword: &str,
) -> Result<(), BvhError> {
    let (name_at, raw, brace) = p.joint_name();
    if raw.is_empty() {
        return Err(p.err(at, format!("expected a joint name after '{keyword}'")));
    }
    // Streaming clients, exporters and the channel map key on names: each must be text,
    // printable and unique.
    let Ok(name) = std::str::from_utf8(raw) else {
        return Err(p.err(
            name_at,
            format!("the joint name {} is not UTF-8 text", show(raw)),
        ));
    };
    if name.chars().any(char::is_control) {
        return Err(p.err(
            name_at,
            format!("the joint name {name:?} holds a control character (NUL, tab...)"),
        ));
    }
    if !p.joint_names.insert(name) {
        return Err(p.err(
            name_at,
            format!("a second joint named '{name}': joint names must be unique"),
        ));
    }
    let name = name.to_string();
    if !brace {
        let (bat, btok) = p.expect_token(&format!("'{{' to open joint '{name}'"))?;
        if btok != b"{" {
            return Err(p.err(
                bat,
                format!("expected '{{' to open joint '{name}', found {}", show(btok)),
            ));
        }
    }
    // `first_channel` is set once the hierarchy is complete (`renumber_channels`).
    sk.joints.push(Joint {
        name,
        parent,
        offset: DVec3::ZERO,
        channels: Vec::new(),
        first_channel: 0,
    });
    stack.push(Open {
        joint: sk.joints.len() - 1,
        has_offset: false,
        has_channels: false,
    });
    Ok(())
}

/// Why a MOTION value could not be read.
enum ValueError {
    NotANumber,
    NotFinite,
}

/// Parse whitespace-separated numbers of `src` into `out`, at most `limit` of them.
/// Returns the offset just after the last value read, or the failing token's offset.
fn parse_values(
    src: &[u8],
    out: &mut Vec<f64>,
    limit: usize,
) -> Result<usize, (usize, usize, ValueError)> {
    let mut pos = 0;
    let n = src.len();
    while out.len() < limit {
        while pos < n && is_ws(src[pos]) {
            pos += 1;
        }
        if pos >= n {
            break;
        }
        let start = pos;
        match fast_float2::parse_partial::<f64, _>(&src[pos..]) {
            Ok((v, used)) if used > 0 && (start + used == n || is_ws(src[start + used])) => {
                if !v.is_finite() {
                    return Err((start, start + used, ValueError::NotFinite));
                }
                out.push(v);
                pos = start + used;
            }
            _ => {
                let mut end = start;
                while end < n && !is_ws(src[end]) {
                    end += 1;
                }
                return Err((start, end, ValueError::NotANumber));
            }
        }
    }
    Ok(pos)
}

/// Parse the MOTION values with all cores; `None` if anything is off, so that the caller
/// re-parses on one thread for the exact error message.
fn parse_values_parallel(data: &[u8], total: usize) -> Option<Vec<f64>> {
    let threads = rayon::current_num_threads().max(1);
    let pieces = (threads * 4).min(data.len() / (64 * 1024)).max(1);
    let mut bounds = vec![0];
    for k in 1..pieces {
        let mut b = data.len() * k / pieces;
        while b < data.len() && !is_ws(data[b]) {
            b += 1;
        }
        if b > *bounds.last()? {
            bounds.push(b);
        }
    }
    bounds.push(data.len());
    let parts: Vec<Option<Vec<f64>>> = bounds
        .par_windows(2)
        .map(|w| {
            let piece = &data[w[0]..w[1]];
            let mut v = Vec::with_capacity(piece.len() / 8);
            match parse_values(piece, &mut v, usize::MAX) {
                Ok(_) => Some(v),
                Err(_) => None,
            }
        })
        .collect();
    let count: usize = parts.iter().map(|p| p.as_ref().map_or(0, Vec::len)).sum();
    if count != total || parts.iter().any(Option::is_none) {
        return None;
    }
    let mut out = Vec::with_capacity(total);
    for p in parts.into_iter().flatten() {
        out.extend_from_slice(&p);
    }
    Some(out)
}

fn channel_label(sk: &Skeleton, c: usize) -> String {
    for j in &sk.joints {
        if c >= j.first_channel && c < j.first_channel + j.channels.len() {
            return format!("'{} {}'", j.name, j.channels[c - j.first_channel].name());
        }
    }
    format!("{c}")
}

/// Parse BVH text. `source_name` is used in error messages (usually the path).
///
/// # Errors
/// A [`BvhError`] naming the line and what was expected, for any malformed input.
pub fn parse(src: &[u8], source_name: &str) -> Result<Motion, BvhError> {
    parse_with(src, source_name, true)
}

/// [`parse`], choosing whether large MOTION sections may be split across threads (the result
/// is the same either way; tests compare the two paths).
///
/// # Errors
/// As [`parse`].
pub fn parse_with(src: &[u8], source_name: &str, allow_parallel: bool) -> Result<Motion, BvhError> {
    let mut p = Parser {
        src,
        pos: 0,
        name: source_name,
        joint_names: std::collections::HashSet::new(),
    };
    let mut sk = parse_hierarchy(&mut p)?;
    sk.renumber_channels();
    p.expect_label("Frames", "after 'MOTION'")?;
    let frames = p.integer("the frame count after 'Frames:'")?;
    p.expect_word("Frame")?;
    p.expect_label("Time", "after 'Frame'")?;
    let ft_at = p.pos;
    let frame_time = p.number("'Frame Time:'")?;
    crate::body::motion::check_frame_time(frame_time)
        .map_err(|e| p.err(ft_at, format!("Frame Time: {e}")))?;
    let c = sk.num_channels();
    let total = frames.checked_mul(c).ok_or_else(|| {
        p.err(
            p.pos,
            format!("{frames} frames x {c} channels is too many values"),
        )
    })?;
    let data = &src[p.pos..];
    let values =
        if allow_parallel && data.len() >= PARALLEL_MIN_BYTES && rayon::current_num_threads() > 1 {
            parse_values_parallel(data, total)
        } else {
            None
        };
    let values = if let Some(v) = values {
        v
    } else {
        // Never trust `Frames:` for the allocation: a hostile header could ask for terabytes.
        let mut v = Vec::with_capacity(total.min(data.len() / 2 + 1));
        let base = p.pos;
        match parse_values(data, &mut v, total) {
            Ok(end) => {
                p.pos = base + end;
            }
            Err((start, end, kind)) => {
                let k = v.len();
                let (f, ch) = (k / c.max(1), k % c.max(1));
                let tok = &src[base + start..base + end];
                let what = match kind {
                    ValueError::NotANumber => "expected a number",
                    ValueError::NotFinite => "expected a finite number",
                };
                return Err(p.err(
                    base + start,
                    format!(
                        "{what} for channel {} of frame {} (of {frames}), found {}",
                        channel_label(&sk, ch),
                        f + 1,
                        show(tok)
                    ),
                ));
            }
        }
        if v.len() < total {
            let k = v.len();
            // Point at the last value read, not at the empty line after it.
            let last = src.iter().rposition(|&b| !is_ws(b)).unwrap_or(0);
            return Err(p.err(last, format!(
                "unexpected end of file: expected {total} values ({frames} frames x {c} channels), \
                 found {k} (frame {} is incomplete or missing)",
                k / c.max(1) + 1
            )));
        }
        if let Some((at, _)) = p.token() {
            return Err(p.err(
                at,
                format!(
                    "unexpected data after the last frame: the file has more values than \
                 {frames} frames x {c} channels"
                ),
            ));
        }
        v
    };
    Motion::new(sk, frame_time, values).map_err(|e| p.err(0, e.to_string()))
}

/// Read and parse a BVH file.
///
/// # Errors
/// [`CoreError::Io`] if it cannot be read, [`CoreError::Bvh`] if it is malformed.
pub fn read_file(path: &Path) -> Result<Motion, CoreError> {
    let bytes = std::fs::read(path).map_err(|e| CoreError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    Ok(parse(&bytes, &path.display().to_string())?)
}

/// The HIERARCHY section of `sk`, and the order in which frame values follow it (joints are
/// written depth-first, which may differ from the skeleton's storage order).
fn hierarchy(sk: &Skeleton) -> (String, Vec<usize>) {
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); sk.num_joints()];
    let mut ends: Vec<Vec<usize>> = vec![Vec::new(); sk.num_joints()];
    for (i, j) in sk.joints.iter().enumerate() {
        if let Some(p) = j.parent {
            children[p].push(i);
        }
    }
    for (i, e) in sk.end_sites.iter().enumerate() {
        ends[e.parent].push(i);
    }
    let mut s = String::with_capacity(64 * sk.num_joints());
    s.push_str("HIERARCHY\n");
    // Explicit stack of (joint, depth, opened): no recursion on deep skeletons.
    let mut stack: Vec<(usize, usize, bool)> = sk
        .joints
        .iter()
        .enumerate()
        .filter(|(_, j)| j.parent.is_none())
        .map(|(i, _)| (i, 0, false))
        .rev()
        .collect();
    let mut written = Vec::with_capacity(sk.num_joints());
    while let Some((j, depth, opened)) = stack.pop() {
        let ind = "\t".repeat(depth);
        let jt = &sk.joints[j];
        if opened {
            for &e in &ends[j] {
                let o = sk.end_sites[e].offset;
                let _ = write!(
                    s,
                    "{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {} {} {}\n{ind}\t}}\n",
                    o.x, o.y, o.z
                );
            }
            let _ = writeln!(s, "{ind}}}");
            continue;
        }
        written.push(j);
        let kw = if jt.parent.is_none() { "ROOT" } else { "JOINT" };
        let _ = write!(s, "{ind}{kw} {}\n{ind}{{\n", jt.name);
        let _ = writeln!(
            s,
            "{ind}\tOFFSET {} {} {}",
            jt.offset.x, jt.offset.y, jt.offset.z
        );
        let _ = write!(s, "{ind}\tCHANNELS {}", jt.channels.len());
        for c in &jt.channels {
            s.push(' ');
            s.push_str(&c.name());
        }
        s.push('\n');
        stack.push((j, depth, true));
        for &c in children[j].iter().rev() {
            stack.push((c, depth + 1, false));
        }
    }
    let value_order = written
        .iter()
        .flat_map(|&j| {
            let jt = &sk.joints[j];
            jt.first_channel..jt.first_channel + jt.channels.len()
        })
        .collect();
    (s, value_order)
}

/// Append one frame's values (skeleton order) as a line in file order.
fn push_frame(s: &mut String, frame: &[f64], value_order: &[usize]) {
    for (k, &ci) in value_order.iter().enumerate() {
        if k > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{}", frame[ci]);
    }
    s.push('\n');
}

/// BVH text for `motion`, with each joint's channel layout kept. Values are written in the
/// shortest form that reads back to the same `f64`, so a load-save-load is exact.
#[must_use]
pub fn write(motion: &Motion) -> String {
    let (mut s, value_order) = hierarchy(&motion.skeleton);
    s.reserve(motion.channels().len() * 12);
    let _ = write!(
        s,
        "MOTION\nFrames: {}\nFrame Time: {}\n",
        motion.num_frames(),
        motion.frame_time
    );
    for f in 0..motion.num_frames() {
        push_frame(&mut s, motion.frame(f), &value_order);
    }
    s
}

/// Digits kept for the frame count of a streamed file, rewritten in place after every frame.
const COUNT_WIDTH: usize = 10;

/// A BVH file written as it is recorded: the header first, with the frame count in a
/// fixed-width field; then each append is one write of its lines followed by rewriting the
/// count in place, so the file on disk is a complete BVH after every frame and a crash keeps
/// everything recorded so far. (A hard kill between the two writes leaves more lines than the
/// count says: [`repair`] recounts them.) A write that fails (a full disk) is undone, the
/// file cut back to its last whole frame, and the writer refuses every later append: what was
/// recorded stays loadable and nothing after a gap is appended.
#[derive(Debug)]
pub struct StreamWriter {
    file: std::fs::File,
    path: String,
    skeleton: Skeleton,
    layout: crate::body::motion::ChannelLayout,
    value_order: Vec<usize>,
    count_at: u64,
    frames: usize,
    /// File length after the last whole frame.
    end: u64,
    /// Why appending stopped, once a write failed.
    failed: Option<String>,
    last: Vec<f64>,
    line: String,
}

impl StreamWriter {
    /// Create (or truncate) `path` and write the header of `skeleton` at `frame_time`.
    ///
    /// # Errors
    /// [`CoreError::Io`] if the file cannot be written, [`CoreError::InvalidArgument`] for a
    /// frame time that is not positive.
    pub fn create(path: &Path, skeleton: Skeleton, frame_time: f64) -> Result<Self, CoreError> {
        use std::io::Write as _;
        crate::body::motion::check_frame_time(frame_time).map_err(CoreError::InvalidArgument)?;
        let name = path.display().to_string();
        let io = |e: std::io::Error| CoreError::Io {
            path: name.clone(),
            message: e.to_string(),
        };
        let (mut head, value_order) = hierarchy(&skeleton);
        head.push_str("MOTION\nFrames: ");
        let count_at = head.len() as u64;
        let _ = write!(head, "{:<COUNT_WIDTH$}\nFrame Time: {frame_time}\n", 0);
        let mut file = std::fs::File::create(path).map_err(io)?;
        file.write_all(head.as_bytes()).map_err(io)?;
        Ok(StreamWriter {
            file,
            path: name,
            layout: crate::body::motion::ChannelLayout::new(&skeleton),
            last: vec![0.0; skeleton.num_channels()],
            skeleton,
            value_order,
            count_at,
            frames: 0,
            end: head.len() as u64,
            failed: None,
            line: String::new(),
        })
    }

    /// The skeleton being recorded.
    #[must_use]
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// Frames in the file.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Why the recording stopped, if a write failed.
    #[must_use]
    pub fn failed(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    /// Append whole frames of channel values (skeleton order, `n × channels`).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] for a length that is not whole frames or a value that
    /// is not finite (nothing is written: a take never holds NaN); [`CoreError::Io`].
    pub fn append_channels(&mut self, values: &[f64]) -> Result<(), CoreError> {
        self.check_open()?;
        let c = self.last.len();
        if c == 0 || values.len() % c != 0 {
            return Err(CoreError::InvalidArgument(format!(
                "{} values are not whole frames of {c} channels",
                values.len()
            )));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::InvalidArgument(format!(
                "value {} of frame {} is {}: recordings hold finite values only",
                i % c,
                self.frames + i / c,
                values[i]
            )));
        }
        self.line.clear();
        for frame in values.chunks_exact(c) {
            push_frame(&mut self.line, frame, &self.value_order);
        }
        self.last.copy_from_slice(&values[values.len() - c..]);
        self.commit(values.len() / c)
    }

    /// Append one frame from local rotations and translations (one per joint; translations
    /// fill the position channels), preceded by `repeat_last` copies of the previous frame
    /// (frames the network lost), all in one write. Euler angles continue the previous
    /// frame's, so curves stay continuous.
    ///
    /// # Errors
    /// As [`StreamWriter::append_channels`], and for a joint count that is not the skeleton's.
    pub fn append_local(
        &mut self,
        rotations: &[glam::DQuat],
        translations: &[DVec3],
        repeat_last: usize,
    ) -> Result<(), CoreError> {
        self.check_open()?;
        let jn = self.skeleton.num_joints();
        if rotations.len() != jn || translations.len() != jn {
            return Err(CoreError::InvalidArgument(format!(
                "{} rotations and {} translations for a skeleton of {jn} joints",
                rotations.len(),
                translations.len()
            )));
        }
        if !(rotations.iter().all(|q| q.is_finite()) && translations.iter().all(|t| t.is_finite()))
        {
            return Err(CoreError::InvalidArgument(format!(
                "frame {} is not finite: recordings hold finite values only",
                self.frames + repeat_last
            )));
        }
        let mut frame = vec![0.0; self.last.len()];
        self.layout
            .frame(rotations, translations, &self.last, &mut frame);
        self.line.clear();
        if self.frames > 0 {
            for _ in 0..repeat_last {
                push_frame(&mut self.line, &self.last, &self.value_order);
            }
        }
        let filled = if self.frames > 0 { repeat_last } else { 0 };
        push_frame(&mut self.line, &frame, &self.value_order);
        self.last = frame;
        self.commit(filled + 1)
    }

    fn check_open(&self) -> Result<(), CoreError> {
        match &self.failed {
            None => Ok(()),
            Some(why) => Err(CoreError::Io {
                path: self.path.clone(),
                message: format!("the recording stopped after {} frames: {why}", self.frames),
            }),
        }
    }

    fn write_count(&mut self, frames: usize) -> std::io::Result<()> {
        use std::io::{Seek, SeekFrom, Write as _};
        let count = format!("{frames:<COUNT_WIDTH$}");
        self.file.seek(SeekFrom::Start(self.count_at))?;
        self.file.write_all(count.as_bytes())?;
        self.file.seek(SeekFrom::End(0)).map(|_| ())
    }

    fn commit(&mut self, frames: usize) -> Result<(), CoreError> {
        use std::io::{Seek, SeekFrom, Write as _};
        let written = self
            .file
            .write_all(self.line.as_bytes())
            .and_then(|()| self.write_count(self.frames + frames));
        match written {
            Ok(()) => {
                self.frames += frames;
                self.end += self.line.len() as u64;
                Ok(())
            }
            Err(e) => {
                // Cut back to the last whole frame (shrinking needs no space, so it works on
                // a full disk) and keep its count: the file loads with what it had.
                let _ = self.file.set_len(self.end);
                let _ = self.write_count(self.frames);
                let _ = self.file.seek(SeekFrom::Start(self.end));
                let message = e.to_string();
                self.failed = Some(message.clone());
                Err(CoreError::Io {
                    path: self.path.clone(),
                    message: format!(
                        "{message}; the recording stopped, keeping its {} frames",
                        self.frames
                    ),
                })
            }
        }
    }

    /// Flush everything to the disk; returns the frame count.
    ///
    /// # Errors
    /// [`CoreError::Io`] if the data cannot be synced.
    pub fn finish(&mut self) -> Result<usize, CoreError> {
        self.file.sync_all().map_err(|e| CoreError::Io {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        Ok(self.frames)
    }
}

/// Make a streamed recording cut short by a hard kill load again: drop a partial last line
/// and set the frame count to the complete lines. Returns the frame count.
///
/// Only a Duet recording is touched: its header must hold the streamed count field (digits
/// padded to the fixed width, then `Frame Time:` on the next line) and parse as a hierarchy.
/// The repaired text goes to a temporary file renamed over the original, so a failure leaves
/// the original as it was.
///
/// # Errors
/// [`CoreError::Io`] if the file cannot be read or written, [`CoreError::InvalidArgument`] if
/// it is not a Duet recording.
pub fn repair(path: &Path) -> Result<usize, CoreError> {
    let name = path.display().to_string();
    let io = |e: std::io::Error| CoreError::Io {
        path: name.clone(),
        message: e.to_string(),
    };
    let not_ours = |why: &str| {
        CoreError::InvalidArgument(format!(
            "{name}: not a Duet recording ({why}); only recordings Duet wrote are repaired"
        ))
    };
    let raw = std::fs::read(path).map_err(io)?;
    let find = |needle: &[u8]| raw.windows(needle.len()).position(|w| w == needle);
    let Some(motion) = find(b"\nMOTION\nFrames: ") else {
        return Err(not_ours("no 'MOTION' then 'Frames: ' line"));
    };
    let count_at = motion + b"\nMOTION\nFrames: ".len();
    let field = raw.get(count_at..count_at + COUNT_WIDTH);
    let streamed = field.is_some_and(|f| {
        let digits = f.iter().take_while(|b| b.is_ascii_digit()).count();
        digits > 0 && f[digits..].iter().all(|&b| b == b' ')
    });
    let k = count_at + COUNT_WIDTH + 1;
    if !streamed
        || raw.get(count_at + COUNT_WIDTH) != Some(&b'\n')
        || !raw[k.min(raw.len())..].starts_with(b"Frame Time:")
    {
        return Err(not_ours(
            "its frame count is not the fixed-width field Duet streams",
        ));
    }
    let body_start = raw[k..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(raw.len(), |p| k + p + 1);
    // The header must be one this parser reads: a stray file with the right words is refused.
    let mut head = raw[..count_at].to_vec();
    head.push(b'0');
    head.extend_from_slice(&raw[count_at + COUNT_WIDTH..body_start]);
    parse(&head, &name).map_err(|e| not_ours(&format!("its header does not parse: {e}")))?;
    let body = &raw[body_start..];
    let end = body.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1);
    #[allow(
        clippy::naive_bytecount,
        reason = "counted once per repair; not worth a crate"
    )]
    let frames = body[..end].iter().filter(|&&b| b == b'\n').count();
    let count = format!("{frames:<COUNT_WIDTH$}");
    if count.len() != COUNT_WIDTH {
        return Err(not_ours("more frames than its count field holds"));
    }
    let mut fixed = Vec::with_capacity(body_start + end);
    fixed.extend_from_slice(&raw[..count_at]);
    fixed.extend_from_slice(count.as_bytes());
    fixed.extend_from_slice(&raw[count_at + COUNT_WIDTH..body_start + end]);
    crate::write_atomic(path, &fixed)?;
    Ok(frames)
}

/// Write `motion` to `path` atomically (see [`crate::write_atomic`]).
///
/// # Errors
/// [`CoreError::Io`] if the file cannot be written.
pub fn write_file(motion: &Motion, path: &Path) -> Result<(), CoreError> {
    crate::write_atomic(path, write(motion).as_bytes())
}
