//! BVH reading and writing for the CLI, with the semantics of `training/rsmt_train/bvh.py`.
//!
//! Reading:
//! - rotations come out as local x, y, z, w quaternions; a joint's rotation channels (any
//!   number, any order) compose in channel order, `q = q_ch1 ⊗ q_ch2 ⊗ q_ch3`, degrees, in f64;
//! - a joint's local translation is its position channels where it has them (they *replace* the
//!   OFFSET, as Blender reads them; an axis without a channel keeps the OFFSET's value), its
//!   OFFSET otherwise; so the root's translation is its world position;
//! - End Sites are not joints; their offsets are kept in [`Bvh::end_sites`];
//! - units are whatever the file uses (cm for every data set here); axes are the file's.
//!
//! Malformed input gives a [`BvhError`] with the 1-based line number; no input text panics.
//! Stricter than bvh.py where that one lets bad data through: non-finite numbers (NaN, inf,
//! or beyond the f32 range) anywhere, a non-finite Frame Time and a negative channel count are errors.

use glam::{Quat, Vec3};

use rsmt::geometry::{
    Axis, EulerOrder, quat_apply, quat_from_axis_sequence_f64, quat_mul, quat_normalize,
    quat_to_euler_f64,
};
use rsmt::skeleton::Skeleton;

/// Upper bound on frames × joints held in memory (guards against absurd inputs).
pub const MAX_FRAME_JOINTS: usize = 1 << 25;

/// What went wrong in a BVH file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BvhErrorKind {
    #[error("unexpected end of file, expected {0}")]
    UnexpectedEof(&'static str),
    #[error("expected {expected}, got {got:?}")]
    Expected { expected: &'static str, got: String },
    #[error("expected a number for {what}, got {got:?}")]
    BadNumber { what: &'static str, got: String },
    #[error("bad channel count {0:?}")]
    BadChannelCount(String),
    #[error("bad channel name {channel:?} for joint {joint:?}")]
    BadChannel { channel: String, joint: String },
    #[error("channel {channel:?} repeated for joint {joint:?}")]
    RepeatedChannel { channel: String, joint: String },
    #[error("duplicate joint name {0:?}")]
    DuplicateName(String),
    #[error("unexpected {0:?} after the hierarchy (only one ROOT is supported)")]
    TrailingTokens(String),
    #[error("no MOTION section")]
    MissingMotion,
    #[error("missing {0:?}")]
    MissingHeader(&'static str),
    #[error("expected {expected:?}, got {got:?}")]
    BadHeader { expected: &'static str, got: String },
    #[error("bad frame count {0:?}")]
    BadFrameCount(String),
    #[error("Frame Time must be positive and finite, got {0:?}")]
    BadFrameTime(String),
    #[error("frame row has {found} values, expected {expected}")]
    RowLength { found: usize, expected: usize },
    #[error("frame row value {0:?} is not a finite number")]
    BadValue(String),
    #[error("'Frames: {declared}' but the file has {found} frame rows")]
    FrameCount { declared: String, found: usize },
    #[error("too large: frames × joints over {MAX_FRAME_JOINTS}")]
    TooLarge,
    #[error("cannot write BVH: {0}")]
    Write(String),
    #[error("{0}")]
    Io(String),
}

/// A BVH error: `line` is 1-based, 0 when the error is not about a line (writing, I/O).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}{kind}", if *line > 0 { format!("line {line}: ") } else { String::new() })]
pub struct BvhError {
    pub line: usize,
    pub kind: BvhErrorKind,
}

fn err<T>(line: usize, kind: BvhErrorKind) -> Result<T, BvhError> {
    Err(BvhError { line, kind })
}

/// At most 40 characters of a token, for messages.
fn clip(s: &str) -> String {
    let mut out: String = s.chars().take(40).collect();
    if out.len() < s.len() {
        out.push('…');
    }
    out
}

/// One BVH channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    /// Exact (case-sensitive) BVH name, as bvh.py.
    pub fn parse(s: &str) -> Option<Channel> {
        Some(match s {
            "Xposition" => Channel::Xposition,
            "Yposition" => Channel::Yposition,
            "Zposition" => Channel::Zposition,
            "Xrotation" => Channel::Xrotation,
            "Yrotation" => Channel::Yrotation,
            "Zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    pub fn axis(self) -> Axis {
        match self {
            Channel::Xposition | Channel::Xrotation => Axis::X,
            Channel::Yposition | Channel::Yrotation => Axis::Y,
            Channel::Zposition | Channel::Zrotation => Axis::Z,
        }
    }

    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }
}

/// A parsed BVH take. Per-frame arrays are frame-major: index `frame * num_joints + joint`.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// Joint names in file (depth-first) order.
    pub names: Vec<String>,
    /// Parent per joint, -1 for the root; `parents[j] < j`.
    pub parents: Vec<i32>,
    /// OFFSET of each joint, file units.
    pub offsets: Vec<Vec3>,
    /// Channels of each joint, as in the file.
    pub channels: Vec<Vec<Channel>>,
    /// End Sites in file order: (joint they hang from, OFFSET).
    pub end_sites: Vec<(usize, Vec3)>,
    /// Seconds per frame.
    pub frame_time: f64,
    pub num_frames: usize,
    /// Local rotations, x y z w (T × J).
    pub rotations: Vec<Quat>,
    /// Local translations: position channels, else OFFSET (T × J). Joint 0's is the root position.
    pub positions: Vec<Vec3>,
}

/// Split into lines on `\n`, `\r\n` or a lone `\r`.
fn split_lines(text: &str) -> Vec<&str> {
    let mut lines = Vec::new();
    let b = text.as_bytes();
    let mut start = 0;
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'\n' || b[i] == b'\r' {
            lines.push(&text[start..i]);
            if b[i] == b'\r' && i + 1 < b.len() && b[i + 1] == b'\n' {
                i += 1;
            }
            start = i + 1;
        }
        i += 1;
    }
    if start < b.len() {
        lines.push(&text[start..]);
    }
    lines
}

struct Tokens<'a> {
    toks: Vec<(&'a str, usize)>,
    i: usize,
}

impl<'a> Tokens<'a> {
    fn new(lines: &[&'a str]) -> Self {
        let mut toks = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            for t in line.split_whitespace() {
                toks.push((t, i + 1));
            }
        }
        Tokens { toks, i: 0 }
    }

    fn last_line(&self) -> usize {
        self.toks.last().map_or(1, |t| t.1)
    }

    fn peek(&self) -> Option<&'a str> {
        self.toks.get(self.i).map(|t| t.0)
    }

    fn next(&mut self, what: &'static str) -> Result<(&'a str, usize), BvhError> {
        match self.toks.get(self.i) {
            Some(&t) => {
                self.i += 1;
                Ok(t)
            }
            None => err(self.last_line(), BvhErrorKind::UnexpectedEof(what)),
        }
    }

    fn expect(&mut self, word: &'static str) -> Result<usize, BvhError> {
        let (t, ln) = self.next(word)?;
        if t != word {
            return err(
                ln,
                BvhErrorKind::Expected {
                    expected: word,
                    got: clip(t),
                },
            );
        }
        Ok(ln)
    }

    fn number(&mut self, what: &'static str) -> Result<f64, BvhError> {
        let (t, ln) = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if (v as f32).is_finite() => Ok(v),
            _ => err(ln, BvhErrorKind::BadNumber { what, got: clip(t) }),
        }
    }
}

/// Hierarchy being built.
#[derive(Default)]
struct Hier {
    names: Vec<String>,
    parents: Vec<i32>,
    offsets: Vec<[f64; 3]>,
    channels: Vec<Vec<Channel>>,
    end_sites: Vec<(usize, Vec3)>,
    seen: std::collections::HashSet<String>,
}

impl Hier {
    /// `{ OFFSET x y z [CHANNELS n ...]` of the joint just pushed onto `names`.
    fn joint_header(&mut self, tk: &mut Tokens) -> Result<(), BvhError> {
        tk.expect("{")?;
        tk.expect("OFFSET")?;
        let off = [
            tk.number("OFFSET x")?,
            tk.number("OFFSET y")?,
            tk.number("OFFSET z")?,
        ];
        self.offsets.push(off);
        let mut chans = Vec::new();
        if tk.peek() == Some("CHANNELS") {
            tk.next("CHANNELS")?;
            let (t, ln) = tk.next("channel count")?;
            let n: usize = t.parse().map_err(|_| BvhError {
                line: ln,
                kind: BvhErrorKind::BadChannelCount(clip(t)),
            })?;
            let joint = self.names.last().cloned().unwrap_or_default();
            for _ in 0..n {
                let (c, cl) = tk.next("channel name")?;
                let Some(ch) = Channel::parse(c) else {
                    return err(
                        cl,
                        BvhErrorKind::BadChannel {
                            channel: clip(c),
                            joint: clip(&joint),
                        },
                    );
                };
                if chans.contains(&ch) {
                    return err(
                        cl,
                        BvhErrorKind::RepeatedChannel {
                            channel: clip(c),
                            joint: clip(&joint),
                        },
                    );
                }
                chans.push(ch);
            }
        }
        self.channels.push(chans);
        Ok(())
    }

    fn add_joint(
        &mut self,
        name: &str,
        parent: i32,
        line: usize,
        tk: &mut Tokens,
    ) -> Result<usize, BvhError> {
        if !self.seen.insert(name.to_owned()) {
            return err(line, BvhErrorKind::DuplicateName(clip(name)));
        }
        self.names.push(name.to_owned());
        self.parents.push(parent);
        self.joint_header(tk)?;
        Ok(self.names.len() - 1)
    }
}

fn parse_hierarchy(lines: &[&str]) -> Result<Hier, BvhError> {
    let mut tk = Tokens::new(lines);
    tk.expect("HIERARCHY")?;
    let mut h = Hier::default();
    tk.expect("ROOT")?;
    let (name, ln) = tk.next("root name")?;
    let root = h.add_joint(name, -1, ln, &mut tk)?;
    // explicit stack of open joints: no recursion, so deep nesting cannot overflow
    let mut stack = vec![root];
    while let Some(&j) = stack.last() {
        let (t, ln) = tk.next("JOINT, End Site or '}'")?;
        match t {
            "}" => {
                stack.pop();
            }
            "JOINT" => {
                let (name, _) = tk.next("joint name")?;
                let k = h.add_joint(name, j as i32, ln, &mut tk)?;
                stack.push(k);
            }
            "End" => {
                tk.expect("Site")?;
                tk.expect("{")?;
                tk.expect("OFFSET")?;
                let o = [
                    tk.number("OFFSET x")?,
                    tk.number("OFFSET y")?,
                    tk.number("OFFSET z")?,
                ];
                tk.expect("}")?;
                h.end_sites
                    .push((j, Vec3::new(o[0] as f32, o[1] as f32, o[2] as f32)));
            }
            _ => {
                return err(
                    ln,
                    BvhErrorKind::Expected {
                        expected: "JOINT, End Site or '}'",
                        got: clip(t),
                    },
                );
            }
        }
    }
    if let Some((t, ln)) = tk.toks.get(tk.i) {
        return err(*ln, BvhErrorKind::TrailingTokens(clip(t)));
    }
    Ok(h)
}

impl Bvh {
    /// Parse BVH text.
    pub fn parse(text: &str) -> Result<Bvh, BvhError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let lines = split_lines(text);
        let Some(motion) = lines
            .iter()
            .position(|l| l.split_whitespace().next() == Some("MOTION"))
        else {
            return err(lines.len().max(1), BvhErrorKind::MissingMotion);
        };
        let h = parse_hierarchy(&lines[..motion])?;
        let nj = h.names.len();

        // MOTION header
        let mut i = motion + 1;
        let mut header = |label: &'static str| -> Result<(String, f64, usize), BvhError> {
            while i < lines.len() && lines[i].trim().is_empty() {
                i += 1;
            }
            if i >= lines.len() {
                return err(lines.len(), BvhErrorKind::MissingHeader(label));
            }
            let line = lines[i].trim();
            let ln = i + 1;
            let Some(rest) = line.strip_prefix(label) else {
                return err(
                    ln,
                    BvhErrorKind::BadHeader {
                        expected: label,
                        got: clip(line),
                    },
                );
            };
            i += 1;
            let rest = rest.trim();
            match rest.parse::<f64>() {
                Ok(v) => Ok((clip(rest), v, ln)),
                Err(_) => err(
                    ln,
                    BvhErrorKind::BadHeader {
                        expected: label,
                        got: clip(line),
                    },
                ),
            }
        };
        let (frames_txt, frames_f, ln) = header("Frames:")?;
        if !(frames_f.is_finite() && frames_f >= 0.0 && frames_f.fract() == 0.0) {
            return err(ln, BvhErrorKind::BadFrameCount(frames_txt));
        }
        let (ft_txt, frame_time, ln) = header("Frame Time:")?;
        if !(frame_time.is_finite() && frame_time > 0.0) {
            return err(ln, BvhErrorKind::BadFrameTime(ft_txt));
        }
        let first_row = i;

        // channel columns per joint
        let n_ch: usize = h.channels.iter().map(Vec::len).sum();
        let mut rot_axes: Vec<Vec<Axis>> = Vec::with_capacity(nj);
        let mut rot_cols: Vec<Vec<usize>> = Vec::with_capacity(nj);
        let mut pos_cols: Vec<[Option<usize>; 3]> = Vec::with_capacity(nj);
        let mut col = 0;
        for chans in &h.channels {
            let (mut ax, mut rc, mut pc) = (Vec::new(), Vec::new(), [None; 3]);
            for &c in chans {
                if c.is_rotation() {
                    ax.push(c.axis());
                    rc.push(col);
                } else {
                    pc[c.axis().index()] = Some(col);
                }
                col += 1;
            }
            rot_axes.push(ax);
            rot_cols.push(rc);
            pos_cols.push(pc);
        }

        let mut rotations = Vec::new();
        let mut positions = Vec::new();
        let mut row = vec![0.0f64; n_ch];
        let mut angles = [0.0f64; 3];
        let mut n_rows = 0usize;
        for (k, line) in lines.iter().enumerate().skip(first_row) {
            let found = line.split_whitespace().count();
            if found == 0 {
                continue;
            }
            if found != n_ch {
                return err(
                    k + 1,
                    BvhErrorKind::RowLength {
                        found,
                        expected: n_ch,
                    },
                );
            }
            for (slot, t) in row.iter_mut().zip(line.split_whitespace()) {
                match t.parse::<f64>() {
                    Ok(v) if (v as f32).is_finite() => *slot = v,
                    _ => return err(k + 1, BvhErrorKind::BadValue(clip(t))),
                }
            }
            n_rows += 1;
            if n_rows.saturating_mul(nj.max(1)) > MAX_FRAME_JOINTS {
                return err(k + 1, BvhErrorKind::TooLarge);
            }
            for j in 0..nj {
                let rc = &rot_cols[j];
                for (a, &c) in angles.iter_mut().zip(rc) {
                    *a = row[c];
                }
                let q = if rc.is_empty() {
                    Quat::IDENTITY
                } else {
                    quat_from_axis_sequence_f64(&rot_axes[j], &angles[..rc.len()], true)
                };
                rotations.push(q);
                let mut p = h.offsets[j];
                for (a, c) in pos_cols[j].iter().enumerate() {
                    if let Some(c) = c {
                        p[a] = row[*c];
                    }
                }
                positions.push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
            }
        }
        if n_rows as f64 != frames_f {
            return err(
                lines.len(),
                BvhErrorKind::FrameCount {
                    declared: frames_txt,
                    found: n_rows,
                },
            );
        }
        Ok(Bvh {
            names: h.names,
            parents: h.parents,
            offsets: h
                .offsets
                .iter()
                .map(|o| Vec3::new(o[0] as f32, o[1] as f32, o[2] as f32))
                .collect(),
            channels: h.channels,
            end_sites: h.end_sites,
            frame_time,
            num_frames: n_rows,
            rotations,
            positions,
        })
    }

    /// Parse bytes; invalid UTF-8 is replaced (as bvh.py's `errors="replace"`).
    pub fn from_bytes(bytes: &[u8]) -> Result<Bvh, BvhError> {
        Bvh::parse(&String::from_utf8_lossy(bytes))
    }

    /// Read and parse a file.
    pub fn read(path: impl AsRef<std::path::Path>) -> Result<Bvh, BvhError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| BvhError {
            line: 0,
            kind: BvhErrorKind::Io(format!("cannot read {}: {e}", path.display())),
        })?;
        Bvh::from_bytes(&bytes)
    }

    #[inline]
    pub fn num_joints(&self) -> usize {
        self.names.len()
    }

    #[inline]
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    pub fn has_position_channels(&self, j: usize) -> bool {
        self.channels[j].iter().any(|c| !c.is_rotation())
    }

    /// Local rotations of one frame (J).
    pub fn frame_rotations(&self, frame: usize) -> &[Quat] {
        let j = self.num_joints();
        &self.rotations[frame * j..(frame + 1) * j]
    }

    /// Local translations of one frame (J).
    pub fn frame_positions(&self, frame: usize) -> &[Vec3] {
        let j = self.num_joints();
        &self.positions[frame * j..(frame + 1) * j]
    }

    /// Root (joint 0) position per frame, file units.
    pub fn root_positions(&self) -> Vec<Vec3> {
        (0..self.num_frames)
            .map(|f| self.positions[f * self.num_joints()])
            .collect()
    }

    /// World positions and rotations of one frame using that frame's translations (bvh.py `fk`).
    /// `gpos`, `grot` must be J long (panics otherwise).
    pub fn fk(&self, frame: usize, gpos: &mut [Vec3], grot: &mut [Quat]) {
        let (rot, pos) = (self.frame_rotations(frame), self.frame_positions(frame));
        assert!(
            gpos.len() == rot.len() && grot.len() == rot.len(),
            "fk: buffers must be J long"
        );
        for j in 0..rot.len() {
            let p = self.parents[j];
            if p < 0 {
                gpos[j] = pos[j];
                grot[j] = rot[j];
            } else {
                let p = p as usize;
                grot[j] = quat_mul(grot[p], rot[j]);
                gpos[j] = gpos[p] + quat_apply(grot[p], pos[j]);
            }
        }
    }

    /// Write this take back (root 6 channels, others 3 in `order`; see [`write_bvh`]); non-root
    /// position channels are dropped.
    pub fn to_text(&self, order: EulerOrder) -> Result<String, BvhError> {
        write_bvh(
            &self.names,
            &self.parents,
            &self.offsets,
            &self.root_positions(),
            &self.rotations,
            self.fps(),
            order,
            Some(&self.end_sites),
        )
    }
}

fn werr<T>(msg: impl Into<String>) -> Result<T, BvhError> {
    err(0, BvhErrorKind::Write(msg.into()))
}

/// numpy `unwrap(x, period=360)` along a sequence, in place.
fn unwrap_degrees(x: &mut [f64]) {
    let Some(&first) = x.first() else { return };
    let (mut prev_raw, mut correction) = (first, 0.0);
    for v in x.iter_mut().skip(1) {
        let raw = *v;
        let dd = raw - prev_raw;
        prev_raw = raw;
        let mut ddmod = (dd + 180.0).rem_euclid(360.0) - 180.0;
        if ddmod == -180.0 && dd > 0.0 {
            ddmod = 180.0;
        }
        if dd.abs() >= 180.0 {
            correction += ddmod - dd;
        }
        *v = raw + correction;
    }
}

/// Write a BVH (bvh.py `write_bvh`): the root has 6 channels (Xposition Yposition Zposition, then
/// rotations in `order`), the others 3 rotations. `offsets` (J) and `hip_pos` (T) in the file's
/// units, `local_rot` (T × J, frame-major, x y z w), `fps` frames per second. `end_sites`: by
/// default every leaf joint gets one at half its own offset (the root, if a leaf, at 0). The root
/// OFFSET is written 0 0 0 (its position channels are absolute). Joints are written depth-first,
/// children in index order, so the file's joint order is that DFS order. Euler angles are
/// unwrapped over time so curves are continuous. Numbers `{:.6}`, Frame Time `{:.8}`.
#[allow(clippy::too_many_arguments)]
pub fn write_bvh<S: AsRef<str>>(
    names: &[S],
    parents: &[i32],
    offsets: &[Vec3],
    hip_pos: &[Vec3],
    local_rot: &[Quat],
    fps: f64,
    order: EulerOrder,
    end_sites: Option<&[(usize, Vec3)]>,
) -> Result<String, BvhError> {
    use std::fmt::Write;
    let nj = names.len();
    let t = hip_pos.len();
    if nj == 0
        || parents.len() != nj
        || offsets.len() != nj
        || Some(local_rot.len()) != t.checked_mul(nj)
    {
        return werr("inconsistent sizes: names/parents/offsets (J), hip_pos (T), local_rot (T·J)");
    }
    if parents[0] != -1
        || parents
            .iter()
            .enumerate()
            .skip(1)
            .any(|(j, &p)| p < 0 || p as usize >= j)
    {
        return werr("parents must have joint 0 as the only root and parents[j] < j");
    }
    for (j, n) in names.iter().enumerate() {
        let n = n.as_ref();
        if n.is_empty()
            || n.chars().any(char::is_whitespace)
            || names[..j].iter().any(|m| m.as_ref() == n)
        {
            return werr(format!(
                "joint name {:?} must be non-empty, unique and without whitespace",
                clip(n)
            ));
        }
    }
    if !(fps.is_finite() && fps > 0.0) {
        return werr(format!("fps must be positive and finite, got {fps}"));
    }
    let finite3 = |v: &Vec3| v.is_finite();
    if !offsets.iter().all(finite3)
        || !hip_pos.iter().all(finite3)
        || !local_rot.iter().all(|q| q.is_finite())
    {
        return werr("non-finite offset, position or rotation");
    }
    let mut children = vec![Vec::new(); nj];
    for j in 1..nj {
        children[parents[j] as usize].push(j);
    }
    let default_ends: Vec<(usize, Vec3)>;
    let end_sites = match end_sites {
        Some(e) => {
            if e.iter().any(|(j, o)| *j >= nj || !o.is_finite()) {
                return werr("end site joint out of range or offset not finite");
            }
            e
        }
        None => {
            default_ends = (0..nj)
                .filter(|&j| children[j].is_empty())
                .map(|j| (j, if j > 0 { offsets[j] * 0.5 } else { Vec3::ZERO }))
                .collect();
            &default_ends
        }
    };

    // Euler angles per joint over time, degrees, unwrapped
    let mut euler = vec![0.0f64; t * nj * 3]; // [joint][frame][axis]
    let mut series = vec![0.0f64; t];
    let mut prev: Vec<Quat> = vec![Quat::IDENTITY; nj];
    for f in 0..t {
        for j in 0..nj {
            let mut q = local_rot[f * nj + j];
            if f > 0 && q.dot(prev[j]) < 0.0 {
                q = -q; // quat_fix_continuity (the angles do not depend on the sign)
            }
            prev[j] = q;
            let e = quat_to_euler_f64(q, order, true);
            for a in 0..3 {
                euler[(j * t + f) * 3 + a] = e[a];
            }
        }
    }
    for j in 0..nj {
        for a in 0..3 {
            for f in 0..t {
                series[f] = euler[(j * t + f) * 3 + a];
            }
            unwrap_degrees(&mut series);
            for f in 0..t {
                euler[(j * t + f) * 3 + a] = series[f];
            }
        }
    }

    let rot_names: Vec<String> = order
        .axes()
        .iter()
        .map(|a| format!("{}rotation", a.letter()))
        .collect();
    let rot_names = rot_names.join(" ");
    let mut out = String::new();
    out.push_str("HIERARCHY\n");
    let mut dfs = Vec::with_capacity(nj);
    // explicit stack: (joint, depth, entered)
    let mut stack = vec![(0usize, 0usize, false)];
    while let Some((j, depth, entered)) = stack.pop() {
        let ind = "  ".repeat(depth);
        if !entered {
            dfs.push(j);
            if j == 0 {
                let _ = writeln!(out, "ROOT {}", names[0].as_ref());
                let _ = writeln!(out, "{ind}{{");
                let _ = writeln!(out, "{ind}  OFFSET 0.000000 0.000000 0.000000");
                let _ = writeln!(
                    out,
                    "{ind}  CHANNELS 6 Xposition Yposition Zposition {rot_names}"
                );
            } else {
                let o = offsets[j];
                let _ = writeln!(out, "{ind}JOINT {}", names[j].as_ref());
                let _ = writeln!(out, "{ind}{{");
                let _ = writeln!(
                    out,
                    "{ind}  OFFSET {:.6} {:.6} {:.6}",
                    o.x as f64, o.y as f64, o.z as f64
                );
                let _ = writeln!(out, "{ind}  CHANNELS 3 {rot_names}");
            }
            stack.push((j, depth, true));
            for &c in children[j].iter().rev() {
                stack.push((c, depth + 1, false));
            }
        } else {
            for (_, e) in end_sites.iter().filter(|(k, _)| *k == j) {
                let _ = writeln!(out, "{ind}  End Site");
                let _ = writeln!(out, "{ind}  {{");
                let _ = writeln!(
                    out,
                    "{ind}    OFFSET {:.6} {:.6} {:.6}",
                    e.x as f64, e.y as f64, e.z as f64
                );
                let _ = writeln!(out, "{ind}  }}");
            }
            let _ = writeln!(out, "{ind}}}");
        }
    }
    out.push_str("MOTION\n");
    let _ = writeln!(out, "Frames: {t}");
    let _ = writeln!(out, "Frame Time: {:.8}", 1.0 / fps);
    for f in 0..t {
        let h = hip_pos[f];
        let _ = write!(out, "{:.6} {:.6} {:.6}", h.x as f64, h.y as f64, h.z as f64);
        for &j in &dfs {
            for a in 0..3 {
                let _ = write!(out, " {:.6}", euler[(j * t + f) * 3 + a]);
            }
        }
        out.push('\n');
    }
    Ok(out)
}

/// Write runtime poses (bundle.md §6.1 layout, `10 + 4·J` floats each, native metres) as a BVH in
/// model units (cm), ZYX, on `skel`'s joints and offsets: the hip's world position is
/// `(root_pos + root_rot · hips_rel) · model_per_metre` and its rotation `root_rot ⊗ local[0]`
/// (features.py `pose_to_global`, which normalises the quaternions first).
pub fn poses_to_bvh(skel: &Skeleton, poses: &[f32], fps: f64) -> Result<String, BvhError> {
    let nj = skel.num_joints();
    let size = 10 + 4 * nj;
    if !poses.len().is_multiple_of(size) {
        return werr(format!(
            "{} floats is not a whole number of {size}-float poses",
            poses.len()
        ));
    }
    let t = poses.len() / size;
    let mut hip = Vec::with_capacity(t);
    let mut rot = Vec::with_capacity(t * nj);
    for p in poses.chunks_exact(size) {
        let q = |i: usize| quat_normalize(Quat::from_xyzw(p[i], p[i + 1], p[i + 2], p[i + 3]));
        let root_pos = Vec3::new(p[0], p[1], p[2]);
        let root_rot = q(3);
        let hips_rel = Vec3::new(p[7], p[8], p[9]);
        hip.push((root_pos + quat_apply(root_rot, hips_rel)) * skel.model_per_metre);
        rot.push(quat_mul(root_rot, q(10)));
        for j in 1..nj {
            rot.push(q(10 + 4 * j));
        }
    }
    write_bvh(
        &skel.names,
        &skel.parents,
        &skel.offsets,
        &hip,
        &rot,
        fps,
        EulerOrder::ZYX,
        None,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rsmt::geometry::quat_from_euler_f64;

    fn close_q(a: Quat, b: Quat, tol: f32) -> bool {
        (a - b).length().min((a + b).length()) <= tol
    }

    const SIMPLE: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 1.0 2.0 3.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 8 -40 0.5
    CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
    JOINT Foot
    {
      OFFSET 0 -40 0
      CHANNELS 2 Xrotation Zrotation
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 95 0 10 20 30 1 2 3 7 8 9 4 5 6 45 -30
1 96 -2 -10 0 170 0 0 0 1 1 1 0 0 0 0 0
";

    #[test]
    fn parses_a_simple_file() {
        let b = Bvh::parse(SIMPLE).unwrap();
        assert_eq!(b.names, ["Hips", "Spine", "Leg", "Foot"]);
        assert_eq!(b.parents, [-1, 0, 0, 2]);
        assert_eq!(b.offsets[2], Vec3::new(8.0, -40.0, 0.5));
        assert_eq!(b.end_sites, vec![(1, Vec3::new(0.0, 5.0, 0.0))]);
        assert_eq!(b.num_frames, 2);
        assert!((b.frame_time - 0.0333333).abs() < 1e-12);
        // root translation = its position channels (they replace the OFFSET)
        assert_eq!(
            b.root_positions(),
            vec![Vec3::new(0.0, 95.0, 0.0), Vec3::new(1.0, 96.0, -2.0)]
        );
        // non-root position channels replace the OFFSET too
        assert_eq!(b.frame_positions(0)[2], Vec3::new(7.0, 8.0, 9.0));
        assert_eq!(b.frame_positions(0)[1], Vec3::new(0.0, 10.0, 0.0));
        // channel order composes in file order: Z X Y for the root
        let q = quat_from_euler_f64([10.0, 20.0, 30.0], EulerOrder::ZXY, true);
        assert!(close_q(b.frame_rotations(0)[0], q, 1e-7));
        let q = quat_from_euler_f64([4.0, 5.0, 6.0], EulerOrder::YXZ, true);
        assert!(close_q(b.frame_rotations(0)[2], q, 1e-7));
        // two rotation channels: X then Z
        let q = quat_from_axis_sequence_f64(&[Axis::X, Axis::Z], &[45.0, -30.0], true);
        assert!(close_q(b.frame_rotations(0)[3], q, 1e-7));
        assert!(close_q(b.frame_rotations(1)[3], Quat::IDENTITY, 1e-7));
        // FK
        let (mut gp, mut gr) = (vec![Vec3::ZERO; 4], vec![Quat::IDENTITY; 4]);
        b.fk(1, &mut gp, &mut gr);
        assert_eq!(gp[0], Vec3::new(1.0, 96.0, -2.0));
        // CRLF and lone CR line endings, a BOM, tabs
        let crlf = format!(
            "\u{feff}{}",
            SIMPLE.replace('\n', "\r\n").replace("  ", "\t")
        );
        assert_eq!(Bvh::parse(&crlf).unwrap(), b);
        assert_eq!(Bvh::parse(&SIMPLE.replace('\n', "\r")).unwrap(), b);
    }

    type Take = (Vec<&'static str>, Vec<i32>, Vec<Vec3>, Vec<Vec3>, Vec<Quat>);

    fn random_take(t: usize) -> Take {
        let names = vec![
            "Hips",
            "LeftUpLeg",
            "LeftLeg",
            "RightUpLeg",
            "Spine",
            "Head",
        ];
        let parents = vec![-1, 0, 1, 0, 0, 4];
        let offsets = vec![
            Vec3::ZERO,
            Vec3::new(9.5, -2.0, 0.25),
            Vec3::new(0.0, -42.0, 0.0),
            Vec3::new(-9.5, -2.0, 0.25),
            Vec3::new(0.0, 12.0, -1.0),
            Vec3::new(0.0, 30.0, 0.0),
        ];
        let mut s = 99u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / ((1u64 << 24) as f32) * 2.0 - 1.0
        };
        let mut hip = Vec::new();
        let mut rot = Vec::new();
        for f in 0..t {
            hip.push(Vec3::new(r() * 10.0, 90.0 + r(), f as f32 * 3.0));
            for _ in 0..names.len() {
                rot.push(quat_normalize(Quat::from_xyzw(r(), r(), r(), r())));
            }
        }
        (names, parents, offsets, hip, rot)
    }

    #[test]
    fn write_read_round_trip() {
        let (names, parents, offsets, hip, rot) = random_take(40);
        for order in EulerOrder::ALL {
            let text =
                write_bvh(&names, &parents, &offsets, &hip, &rot, 30.0, order, None).unwrap();
            let b = Bvh::parse(&text).unwrap();
            assert_eq!(b.names, names);
            assert_eq!(b.parents, parents);
            assert_eq!(b.num_frames, 40);
            assert!((b.fps() - 30.0).abs() < 1e-5);
            for (a, e) in b.offsets.iter().zip(&offsets).skip(1) {
                assert!((*a - *e).abs().max_element() < 1e-6);
            }
            // leaves get an End Site at half their offset
            assert_eq!(b.end_sites.len(), 3);
            assert!(
                b.end_sites
                    .iter()
                    .any(|&(j, o)| j == 5 && (o - Vec3::new(0.0, 15.0, 0.0)).length() < 1e-6)
            );
            for f in 0..40 {
                assert!((b.root_positions()[f] - hip[f]).abs().max_element() < 1e-5);
                for j in 0..names.len() {
                    let (a, e) = (b.frame_rotations(f)[j], rot[f * names.len() + j]);
                    assert!(
                        close_q(a, e, 2e-6 * 10.0),
                        "{order} f{f} j{j}: {a:?} vs {e:?}"
                    );
                }
            }
            // writing what was read and reading it again changes nothing beyond rounding
            let b2 = Bvh::parse(&b.to_text(order).unwrap()).unwrap();
            assert_eq!(
                (&b2.names, &b2.parents, b2.end_sites.len()),
                (&b.names, &b.parents, 3)
            );
            for (a, e) in b2.rotations.iter().zip(&b.rotations) {
                assert!(close_q(*a, *e, 2e-6 * 10.0));
            }
        }
    }

    #[test]
    fn unwrap_keeps_curves_continuous() {
        // a steady yaw spin: the written Y angles keep increasing past 180
        let names = ["Root", "Child"];
        let parents = [-1, 0];
        let offsets = [Vec3::ZERO, Vec3::Y];
        let t = 20;
        let hip = vec![Vec3::ZERO; t];
        let mut rot = Vec::new();
        for f in 0..t {
            rot.push(rsmt::geometry::yaw_quat(f as f32 * 0.5));
            rot.push(Quat::IDENTITY);
        }
        // YXZ: the yaw is the first angle, in ±180 before unwrapping
        let text = write_bvh(
            &names,
            &parents,
            &offsets,
            &hip,
            &rot,
            60.0,
            EulerOrder::YXZ,
            None,
        )
        .unwrap();
        let ys: Vec<f64> = text
            .lines()
            .skip_while(|l| !l.starts_with("Frame Time"))
            .skip(1)
            .map(|l| l.split_whitespace().nth(3).unwrap().parse().unwrap())
            .collect();
        assert_eq!(ys.len(), t);
        for w in ys.windows(2) {
            assert!((w[1] - w[0] - 0.5f64.to_degrees()).abs() < 1e-3, "{w:?}");
        }
        assert!(ys[t - 1] > 500.0);
        let mut x = [170.0, -170.0, -150.0, 179.0, -179.0];
        unwrap_degrees(&mut x);
        assert_eq!(x, [170.0, 190.0, 210.0, 179.0, 181.0]);
    }

    #[test]
    fn poses_round_trip_through_bvh() {
        let skel = Skeleton::xsens23();
        let nj = skel.num_joints();
        let mut poses = Vec::new();
        for f in 0..5 {
            poses.extend_from_slice(&[0.1, 0.0, 0.05 * f as f32]);
            poses.extend_from_slice(&rsmt::geometry::yaw_quat(0.3).to_array());
            poses.extend_from_slice(&[0.0, 0.93, 0.01]);
            for j in 0..nj {
                let q = rsmt::geometry::quat_from_axis_angle(
                    Vec3::new(1.0, j as f32, 0.5),
                    0.1 * f as f32,
                );
                poses.extend_from_slice(&q.to_array());
            }
        }
        let text = poses_to_bvh(&skel, &poses, 30.0).unwrap();
        let b = Bvh::parse(&text).unwrap();
        assert_eq!(b.names, skel.names);
        assert_eq!(b.parents, skel.parents);
        let (mut gp, mut gr) = (vec![Vec3::ZERO; nj], vec![Quat::IDENTITY; nj]);
        let (mut sp, mut sr) = (vec![Vec3::ZERO; nj], vec![Quat::IDENTITY; nj]);
        for f in 0..5 {
            b.fk(f, &mut gp, &mut gr);
            let p = &poses[f * (10 + 4 * nj)..];
            let rr = Quat::from_xyzw(p[3], p[4], p[5], p[6]);
            let hip = (Vec3::new(p[0], p[1], p[2]) + rr * Vec3::new(p[7], p[8], p[9])) * 100.0;
            let mut local: Vec<Quat> = (0..nj)
                .map(|j| {
                    Quat::from_xyzw(p[10 + 4 * j], p[11 + 4 * j], p[12 + 4 * j], p[13 + 4 * j])
                })
                .collect();
            local[0] = rr * local[0];
            skel.fk(hip, &local, &mut sp, &mut sr);
            for j in 0..nj {
                assert!((gp[j] - sp[j]).abs().max_element() < 1e-3, "f{f} j{j}");
            }
        }
        assert!(poses_to_bvh(&skel, &poses[1..], 30.0).is_err());
    }

    #[test]
    fn write_rejects_bad_input() {
        let (names, parents, offsets, hip, rot) = random_take(3);
        let w = |n: &[&str], p: &[i32], h: &[Vec3], r: &[Quat], fps: f64| {
            write_bvh(n, p, &offsets, h, r, fps, EulerOrder::ZYX, None)
        };
        assert!(w(&names, &parents, &hip, &rot, 30.0).is_ok());
        assert!(w(&names, &parents, &hip, &rot[1..], 30.0).is_err());
        assert!(w(&names, &parents, &hip, &rot, 0.0).is_err());
        assert!(w(&names, &parents, &hip, &rot, f64::NAN).is_err());
        assert!(w(&names, &[-1, 0, 1, 0, 0, 6], &hip, &rot, 30.0).is_err());
        assert!(w(&names, &[-1, 0, 1, -1, 0, 4], &hip, &rot, 30.0).is_err());
        let mut bad = names.clone();
        bad[2] = "Left Leg";
        assert!(w(&bad, &parents, &hip, &rot, 30.0).is_err());
        bad[2] = "Hips";
        assert!(w(&bad, &parents, &hip, &rot, 30.0).is_err());
        let mut h = hip.clone();
        h[1].x = f32::NAN;
        assert!(w(&names, &parents, &h, &rot, 30.0).is_err());
        // empty take is fine
        let text = write_bvh(
            &names,
            &parents,
            &offsets,
            &[],
            &[],
            30.0,
            EulerOrder::ZYX,
            None,
        )
        .unwrap();
        assert_eq!(Bvh::parse(&text).unwrap().num_frames, 0);
    }

    fn kind(text: &str) -> (usize, BvhErrorKind) {
        let e = Bvh::parse(text).unwrap_err();
        (e.line, e.kind)
    }

    /// 1-based line of the first occurrence of `needle` in SIMPLE.
    fn line_of(needle: &str) -> usize {
        SIMPLE.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    #[test]
    fn malformed_inputs_are_errors_with_lines() {
        let row1 = line_of("0 95 0 10");
        let row2 = line_of("1 96 -2");
        // wrong value count on the second row
        let t = SIMPLE.replace(
            "1 96 -2 -10 0 170 0 0 0 1 1 1 0 0 0 0 0",
            "1 96 -2 -10 0 170 0 0 0 1 1 1 0 0 0 0",
        );
        assert_eq!(
            kind(&t),
            (
                row2,
                BvhErrorKind::RowLength {
                    found: 16,
                    expected: 17
                }
            )
        );
        let t = SIMPLE.replace("0 95 0 10", "0 95 0 10 11");
        assert_eq!(
            kind(&t),
            (
                row1,
                BvhErrorKind::RowLength {
                    found: 18,
                    expected: 17
                }
            )
        );
        // missing MOTION
        let t = SIMPLE.replace("MOTION", "MOTON");
        assert_eq!(kind(&t).1, BvhErrorKind::MissingMotion);
        // bad channel name, repeated channel
        let l = line_of("CHANNELS 3 Zrotation");
        let t = SIMPLE.replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Zrotation Xrotaton Yrotation",
        );
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadChannel { .. }) if x == l));
        let t = SIMPLE.replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Zrotation xrotation Yrotation",
        );
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadChannel { .. }) if x == l));
        let t = SIMPLE.replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Zrotation Xrotation Zrotation",
        );
        assert!(matches!(kind(&t), (x, BvhErrorKind::RepeatedChannel { .. }) if x == l));
        // Frames mismatch (declared 3 or 1, 2 rows)
        let t = SIMPLE.replace("Frames: 2", "Frames: 3");
        assert!(matches!(
            kind(&t).1,
            BvhErrorKind::FrameCount { found: 2, .. }
        ));
        let t = SIMPLE.replace("Frames: 2", "Frames: 1");
        assert!(matches!(
            kind(&t).1,
            BvhErrorKind::FrameCount { found: 2, .. }
        ));
        // NaN, inf, overflow and junk values
        let t = SIMPLE.replace("0 95 0 10", "0 NaN 0 10");
        assert_eq!(kind(&t), (row1, BvhErrorKind::BadValue("NaN".into())));
        for bad in ["inf", "-infinity", "1e999", "1e39", "9x5", "0x10", "1,5"] {
            let t = SIMPLE.replace("0 95 0 10", &format!("0 {bad} 0 10"));
            assert_eq!(
                kind(&t),
                (row1, BvhErrorKind::BadValue(bad.into())),
                "{bad}"
            );
        }
        let l = line_of("OFFSET 0 10 0");
        let t = SIMPLE.replace("OFFSET 0 10 0", "OFFSET 0 nan 0");
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadNumber { .. }) if x == l));
        // headers
        let l = line_of("Frames:");
        let t = SIMPLE.replace("Frames: 2", "Frames: 2.5");
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadFrameCount(_)) if x == l));
        let t = SIMPLE.replace("Frames: 2", "Frames: -2");
        assert!(matches!(kind(&t).1, BvhErrorKind::BadFrameCount(_)));
        let t = SIMPLE.replace("Frames: 2", "Frames: two");
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadHeader { .. }) if x == l));
        let t = SIMPLE.replace("Frames: 2", "Frame: 2");
        assert!(matches!(kind(&t).1, BvhErrorKind::BadHeader { .. }));
        let l = line_of("Frame Time:");
        let t = SIMPLE.replace("Frame Time: 0.0333333", "Frame Time: 0");
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadFrameTime(_)) if x == l));
        let t = SIMPLE.replace("Frame Time: 0.0333333", "Frame Time: inf");
        assert!(matches!(kind(&t).1, BvhErrorKind::BadFrameTime(_)));
        let cut = &SIMPLE[..SIMPLE.find("Frame Time").unwrap()];
        assert!(matches!(
            kind(cut).1,
            BvhErrorKind::MissingHeader("Frame Time:")
        ));
        // hierarchy structure
        let l = line_of("CHANNELS 2");
        let t = SIMPLE.replace("CHANNELS 2 Xrotation", "CHANNELS -2 Xrotation");
        assert!(matches!(kind(&t), (x, BvhErrorKind::BadChannelCount(_)) if x == l));
        let l = line_of("JOINT Foot");
        let t = SIMPLE.replace("JOINT Foot", "JOINT Spine");
        assert!(matches!(kind(&t), (x, BvhErrorKind::DuplicateName(_)) if x == l));
        let t = SIMPLE.replace("HIERARCHY", "HIERARCH");
        assert!(matches!(kind(&t), (1, BvhErrorKind::Expected { .. })));
        let t = SIMPLE.replacen("}\nMOTION", "}\nROOT Other { OFFSET 0 0 0 }\nMOTION", 1);
        assert!(matches!(kind(&t).1, BvhErrorKind::TrailingTokens(_)));
        let t = SIMPLE.replacen("}\nMOTION", "\nMOTION", 1);
        assert!(matches!(kind(&t).1, BvhErrorKind::UnexpectedEof(_)));
        let l = line_of("End Site");
        let t = SIMPLE.replace("End Site", "End Sight");
        assert!(matches!(kind(&t), (x, BvhErrorKind::Expected { .. }) if x == l));
        let l = line_of("JOINT Leg");
        let t = SIMPLE.replace("JOINT Leg", "JOIN Leg");
        assert!(matches!(kind(&t), (x, BvhErrorKind::Expected { .. }) if x == l));
        assert!(Bvh::parse("").is_err());
        assert!(Bvh::parse("MOTION").is_err());
        // messages carry the line
        let e = Bvh::parse(&SIMPLE.replace("0 95 0 10", "0 NaN 0 10")).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("line {row1}: frame row value \"NaN\" is not a finite number")
        );
        assert!(
            Bvh::read("/nonexistent/file.bvh")
                .unwrap_err()
                .to_string()
                .contains("cannot read")
        );
    }

    #[test]
    fn never_panics_on_garbage() {
        // every prefix, and single-byte corruptions of a valid file, parse or fail cleanly
        let text = SIMPLE;
        for cut in 0..text.len() {
            if text.is_char_boundary(cut) {
                let _ = Bvh::parse(&text[..cut]);
            }
        }
        let bytes = text.as_bytes();
        let mut s = 5u64;
        for _ in 0..3000 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let mut b = bytes.to_vec();
            let pos = (s >> 33) as usize % b.len();
            b[pos] = (s >> 20) as u8;
            let _ = Bvh::from_bytes(&b);
            b.remove(pos);
            let _ = Bvh::from_bytes(&b);
        }
        // deep nesting and huge declared counts
        let mut deep = String::from(
            "HIERARCHY\nROOT r { OFFSET 0 0 0 CHANNELS 3 Xrotation Yrotation Zrotation\n",
        );
        for i in 0..20000 {
            deep.push_str(&format!("JOINT j{i} {{ OFFSET 0 1 0\n"));
        }
        assert!(Bvh::parse(&deep).is_err());
        let huge = SIMPLE
            .replace("Frames: 2", "Frames: 1e300")
            .replace("CHANNELS 2", "CHANNELS 99999999999");
        assert!(Bvh::parse(&huge).is_err());
        let huge = SIMPLE.replace("Frames: 2", "Frames: 1e300");
        assert!(Bvh::parse(&huge).is_err());
    }
}
