//! How a batch is cut into parts (docs/ARCHITECTURE.md §7): independent pieces of one batch
//! step, each a list of characters of one group (one model, one style length T') that run the
//! networks together. [`crate::batch::step_batch`] and [`crate::clock::advance_batch`] run the
//! parts one after the other; [`crate::job::BatchJob`] hands them to the host's worker threads.
//! Both run the same parts, in the same order inside each part, through the same engine code,
//! so their poses are bit-identical: tract's results depend on the batch size of a run and on
//! where a row sits in it, so the cut is part of the computation and never depends on how many
//! threads run it.
//!
//! The cut depends only on the batch (the characters, in the caller's order, their models,
//! style lengths, styles and what each must do this frame), never on the machine:
//!
//! - **Classes.** A character about to take the first step of a transition (a target pending,
//!   or planned by `prepare_batch` and not stepped yet) is *starting*: it runs the `target` and
//!   `phase` graphs and 8 warm-up `step` runs before its step. One in a transition is
//!   *steady*. The others (holding, or not due a frame in an advance) run no network and are
//!   *idle*. `prepare_batch` leaves a character starting, so `prepare_batch` then `step_batch`
//!   cuts as `step_batch` alone and gives its bits.
//! - **Sizes.** A group's starting characters are cut into `max(1, ⌊√(n/16)⌋)` parts, and so
//!   are its steady ones, apart: 32 rows a part at 64, 64 at 256, 128 at 1024. Every part pays
//!   a run's fixed cost (its weights read once more: about 10 rows' worth on the shipped
//!   model, benches/RESULTS.md), so run one after the other the parts cost at most about 14%
//!   more than one run of the whole group, while the parts available to workers grow with the
//!   batch. Starting characters pay ten runs' fixed cost per part, so they are kept apart from
//!   the steady ones and their warm-ups are not spread over every part.
//! - **Styles.** Within a class the characters are ordered by style (styles in order of first
//!   appearance, characters in the caller's order), and a cut moves to the nearest style
//!   boundary within a quarter of a part, so that a style's rows stay in one shared-style run
//!   where they can ([`crate::batch`]'s thresholds apply within each part).
//! - **Idle characters** are dealt round-robin over their group's parts (they only copy and
//!   convert a pose); a group with nothing else to do gets one part of them.

use crate::character::state::CharacterState;

/// What a character does in this batch call, for the cut.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Work {
    /// Runs no network (holding, or not due a frame).
    Idle,
    /// Steps an ongoing transition.
    Steady,
    /// Resolves a new plan (or was just prepared) and takes its first step.
    Starting,
}

impl Work {
    /// A step's work for `state` (one with a style).
    pub fn of_step(state: &CharacterState) -> Work {
        let t = &state.transition;
        if state.plan.active || (t.active && t.k == 0) {
            Work::Starting
        } else if t.active {
            Work::Steady
        } else {
            Work::Idle
        }
    }
}

/// The engine a part runs on: its group (model, T') and its slot among the group's parts.
/// Slots are stable while a batch's composition is, so each part keeps tract states of its
/// own sizes and a steady step allocates nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct PartKey {
    pub model: usize,
    pub style_frames: usize,
    pub slot: u32,
}

/// One part: `order[start..end]` in [`Parts`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Part {
    pub start: usize,
    pub end: usize,
    pub key: PartKey,
}

/// Rows per part grow as the square root of a class's rows: `⌊√(n / PART_SCALE)⌋` parts.
const PART_SCALE: usize = 16;

/// Parts for `n` characters of one class of one group.
fn part_count(n: usize) -> usize {
    (n / PART_SCALE).isqrt().max(1).min(n.max(1))
}

/// The rows of each part that a group of `rows` characters of one class and one style is cut
/// into (for tools that reproduce a batch's runs, as `rsmt bench` does to count tract's own
/// allocations).
pub fn rows_per_part(rows: usize) -> impl Iterator<Item = usize> {
    let k = part_count(rows);
    (0..k).map(move |j| (j + 1) * rows / k - j * rows / k)
}

/// A batch's cut, with the buffers it is computed in (reused, so a steady step allocates
/// nothing).
#[derive(Debug, Default)]
pub(crate) struct Parts {
    /// The characters (indices into the batch), part after part.
    pub order: Vec<usize>,
    pub parts: Vec<Part>,
    /// Per character: its group, or `usize::MAX` when it takes no part.
    group_of: Vec<usize>,
    /// Per character: the rank of its style in its class list.
    rank: Vec<usize>,
    groups: Vec<(usize, usize)>,
    styles: Vec<usize>,
    list: Vec<usize>,
    idle: Vec<usize>,
    cuts: Vec<usize>,
}

/// What the cut needs of a character: its group (model pointer, T'), its style (a pointer,
/// compared only for equality) and its work; `None` for one that takes no part.
pub(crate) type Info = Option<((usize, usize), usize, Work)>;

impl Parts {
    /// Cuts the `n` characters that `info` describes (see the module docs).
    pub fn plan(&mut self, n: usize, info: impl Fn(usize) -> Info) {
        self.order.clear();
        self.parts.clear();
        self.groups.clear();
        self.group_of.clear();
        self.group_of.resize(n, usize::MAX);
        self.rank.clear();
        self.rank.resize(n, 0);
        for i in 0..n {
            if let Some((key, _, _)) = info(i) {
                let g = match self.groups.iter().position(|k| *k == key) {
                    Some(g) => g,
                    None => {
                        self.groups.push(key);
                        self.groups.len() - 1
                    }
                };
                self.group_of[i] = g;
            }
        }
        for g in 0..self.groups.len() {
            let (model, style_frames) = self.groups[g];
            let first_part = self.parts.len();
            for (class, slot0) in [(Work::Starting, 0u32), (Work::Steady, 1)] {
                self.list.clear();
                self.list.extend(
                    (0..n).filter(|&i| {
                        self.group_of[i] == g && info(i).is_some_and(|x| x.2 == class)
                    }),
                );
                if self.list.is_empty() {
                    continue;
                }
                // Styles in order of first appearance, then the caller's order.
                self.styles.clear();
                for &i in &self.list {
                    let s = info(i).map_or(0, |x| x.1);
                    self.rank[i] = match self.styles.iter().position(|&t| t == s) {
                        Some(r) => r,
                        None => {
                            self.styles.push(s);
                            self.styles.len() - 1
                        }
                    };
                }
                let rank = &self.rank;
                self.list.sort_unstable_by_key(|&i| (rank[i], i));
                cut(
                    &self.list,
                    rank,
                    part_count(self.list.len()),
                    &mut self.cuts,
                );
                let mut start = 0;
                for (j, &end) in self.cuts.iter().enumerate() {
                    let slot = 2 * j as u32 + slot0;
                    let key = PartKey {
                        model,
                        style_frames,
                        slot,
                    };
                    push_part(
                        &mut self.order,
                        &mut self.parts,
                        &self.list[start..end],
                        key,
                    );
                    start = end;
                }
            }
            self.idle.clear();
            self.idle.extend(
                (0..n).filter(|&i| {
                    self.group_of[i] == g && info(i).is_some_and(|x| x.2 == Work::Idle)
                }),
            );
            if self.idle.is_empty() {
                continue;
            }
            let weighted = self.parts.len() - first_part;
            if weighted == 0 {
                let key = PartKey {
                    model,
                    style_frames,
                    slot: 1,
                };
                push_part(&mut self.order, &mut self.parts, &self.idle, key);
                continue;
            }
            // Deal the idle characters round-robin: rebuild this group's stretch of `order`.
            let from = self.parts[first_part].start;
            self.list.clear();
            self.list.extend_from_slice(&self.order[from..]);
            self.order.truncate(from);
            for p in first_part..self.parts.len() {
                let (s, e) = (self.parts[p].start, self.parts[p].end);
                let at = self.order.len();
                self.order.extend_from_slice(&self.list[s - from..e - from]);
                let j = p - first_part;
                self.order
                    .extend(self.idle.iter().skip(j).step_by(weighted).copied());
                self.parts[p].start = at;
                self.parts[p].end = self.order.len();
            }
        }
    }
}

/// Appends a part of `rows` to `order` and `parts`.
fn push_part(order: &mut Vec<usize>, parts: &mut Vec<Part>, rows: &[usize], key: PartKey) {
    let start = order.len();
    order.extend_from_slice(rows);
    parts.push(Part {
        start,
        end: order.len(),
        key,
    });
}

/// Ends of `k` consecutive pieces of `list` (ordered by style, `rank[i]` its style's rank) of
/// about equal length, each end moved to the nearest style boundary within a quarter of a
/// piece; into `cuts`, the last one `list.len()`.
fn cut(list: &[usize], rank: &[usize], k: usize, cuts: &mut Vec<usize>) {
    let n = list.len();
    cuts.clear();
    let tol = n / (4 * k);
    let mut prev = 0;
    for j in 1..k {
        let ideal = j * n / k;
        // Keep at least one row for each piece still to come.
        let (lo, hi) = (prev + 1, n - (k - j));
        let boundary = |b: usize| b > 0 && b < n && rank[list[b - 1]] != rank[list[b]];
        let snapped = (0..=tol)
            .flat_map(|d| [ideal.checked_sub(d), Some(ideal + d)])
            .flatten()
            .find(|&b| (lo..=hi).contains(&b) && boundary(b));
        let at = snapped.unwrap_or(ideal).clamp(lo, hi);
        cuts.push(at);
        prev = at;
    }
    cuts.push(n);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(works: &[(usize, usize, Work)]) -> (Vec<usize>, Vec<Part>) {
        let mut p = Parts::default();
        p.plan(works.len(), |i| {
            let (g, s, w) = works[i];
            Some(((g, 111), s, w))
        });
        (p.order, p.parts)
    }

    fn sizes(parts: &[Part]) -> Vec<usize> {
        parts.iter().map(|p| p.end - p.start).collect()
    }

    #[test]
    fn parts_grow_as_the_square_root_of_the_rows() {
        let counts: Vec<usize> = [1, 7, 63, 64, 143, 144, 255, 256, 1024]
            .into_iter()
            .map(part_count)
            .collect();
        assert_eq!(counts, [1, 1, 1, 2, 2, 3, 3, 4, 8]);
        let steady = vec![(0, 0, Work::Steady); 256];
        let (order, parts) = plan(&steady);
        assert_eq!(sizes(&parts), [64; 4]);
        assert_eq!(order, (0..256).collect::<Vec<_>>());
        for n in [1, 7, 64, 100, 256, 1000] {
            let (_, parts) = plan(&vec![(0, 0, Work::Steady); n]);
            assert_eq!(
                sizes(&parts),
                rows_per_part(n).collect::<Vec<_>>(),
                "{n} rows"
            );
        }
    }

    #[test]
    fn classes_and_groups_get_parts_of_their_own() {
        // Group 0: 3 starting, 4 idle, 71 steady; group 1: 2 idle (characters 7 and 47).
        let w: Vec<_> = (0..80)
            .map(|i| match i {
                7 | 47 => (1, 0, Work::Idle),
                0..3 => (0, 0, Work::Starting),
                3..8 => (0, 0, Work::Idle),
                _ => (0, 0, Work::Steady),
            })
            .collect();
        let (order, parts) = plan(&w);
        assert_eq!(parts.len(), 4, "{parts:?}");
        assert_eq!(
            &order[..5],
            &[0, 1, 2, 3, 6],
            "starting, then the idles dealt to it"
        );
        let slots: Vec<u32> = parts.iter().map(|p| p.key.slot).collect();
        assert_eq!(slots, [0, 1, 3, 1]);
        assert_eq!(sizes(&parts[1..3]), [35 + 1, 36 + 1]);
        assert_eq!(
            &order[parts[3].start..],
            &[7, 47],
            "group 1: one part of idles"
        );
        let mut all = order.clone();
        all.sort_unstable();
        assert_eq!(all, (0..80).collect::<Vec<_>>(), "every character once");
    }

    #[test]
    fn cuts_move_to_style_boundaries_within_a_quarter_part() {
        // 64 steady, two styles interleaved: 28 of style 5 (first seen at 1), 36 of style 3.
        let style = |i: usize| if i % 2 == 1 && i < 56 { 5 } else { 3 };
        let w: Vec<_> = (0..64).map(|i| (0, style(i), Work::Steady)).collect();
        let (order, parts) = plan(&w);
        assert_eq!(
            sizes(&parts),
            [36, 28],
            "the cut at 32 moved to the boundary at 36"
        );
        assert!(
            order[..36].iter().all(|&i| style(i) == 3),
            "style 3 was seen first"
        );
        assert!(
            order[36..].windows(2).all(|p| p[0] < p[1]),
            "caller order within a style"
        );
        // Styles of 15, 32 and 17 rows: no boundary within 8 rows of 32, so the cut stays.
        let style = |i: usize| match i {
            _ if i % 2 == 1 => 9,
            0..30 => 4,
            _ => 6,
        };
        let w: Vec<_> = (0..64).map(|i| (0, style(i), Work::Steady)).collect();
        let (order, parts) = plan(&w);
        assert_eq!(sizes(&parts), [32, 32]);
        assert!(order[..15].iter().all(|&i| style(i) == 4));
        assert!(order[15..47].iter().all(|&i| style(i) == 9));
    }
}
