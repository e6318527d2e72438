//! Shards of a simulation batch and their merge (README, "Beyond one machine").
//!
//! A batch of T runs (scenarios × Monte Carlo runs, [`crate::sim::batch`]) is split into N
//! contiguous, balanced shards: with q = ⌊T/N⌋ and r = T mod N, shard I (0 ≤ I < N) holds the
//! runs of batch index [I·q + min(I, r), (I + 1)·q + min(I + 1, r)) — the first r shards one
//! run more than the others ([`shard_range`]). N ≤ T, so no shard is empty. A run's seed and
//! stream depend only on the request and its batch index, so a run computed in a shard is the
//! same bits as in the whole batch.
//!
//! `ftsmc-studio simulate FILE --shard I/N` prints the shard's result: the result JSON of
//! `simulate`, its `runs` those of the shard (with their batch indices) and its `summary` of
//! them, plus a header `shard` ([`ShardHeader`]: index, count, the SHA-256 of the request's
//! canonical JSON, the batch's run count, the studio version). Its recording (`--out`) has
//! the recording id `{request_sha256}.shard-{I}-of-{N}`.
//!
//! [`merge`] reads N shard results, checks that they are one request's N shards (same hash,
//! count, version and run count, every index once, each holding exactly its runs), recomputes
//! the summary and theory note from all runs ([`crate::sim::Summary::of`], the same code in
//! the same order as one machine), and writes the result JSON of a one-machine `simulate`
//! of the request byte for byte: the runs' text is copied verbatim from the shards, and the
//! rest is serialised as `simulate` serialises it. It streams: a shard file is read twice
//! (checked, then copied), and only the runs' summary inputs ([`crate::sim::RunDigest`]) of
//! every shard are held, never their traces. With recordings, [`merge`] also writes one
//! recording of all the shards' recorded runs ([`crate::record::merge_rrd`]).

use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use sha2::{Digest, Sha256};

use crate::sim::{RunDigest, SimulateRequestDto, SimulationOutcome, Summary};

/// The studio version written into every shard header; shards of different versions are not
/// merged (their runs need not be the same bits).
pub const STUDIO_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Shard I of N (`--shard I/N`), checked: N ≥ 1 and I < N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    /// I (0-based).
    pub index: usize,
    /// N.
    pub count: usize,
}

/// A bad `--shard`, a shard count the batch cannot take, or shards that cannot be merged.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    /// `--shard` is not `I/N` with 0 ≤ I < N.
    #[error("--shard {given}: {why}; write I/N with 0 ≤ I < N, e.g. --shard 0/4 … --shard 3/4")]
    Spec {
        /// What was given.
        given: String,
        /// What is wrong with it.
        why: String,
    },
    /// More shards than runs.
    #[error(
        "{count} shards for a batch of {total_runs} runs: every shard needs at least one run; use N ≤ {total_runs}"
    )]
    TooManyShards {
        /// N.
        count: usize,
        /// T.
        total_runs: usize,
    },
    /// No shard given to merge.
    #[error("no shard result given: merge SHARD.json… (the outputs of `simulate --shard I/N`)")]
    NoShards,
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file is not a shard result.
    #[error("{path}: not a shard result ({why}); merge reads the JSON that `simulate FILE --shard I/N` prints")]
    NotAShard {
        /// The file.
        path: String,
        /// Why.
        why: String,
    },
    /// Two shard files disagree about the batch they belong to.
    #[error(
        "{path} is a shard of another batch than {first}: {what} differs ({theirs} vs {ours}); merge only the N shards of one request, run with one studio version"
    )]
    OtherBatch {
        /// The file.
        path: String,
        /// The first shard's file.
        first: String,
        /// Which header member differs.
        what: &'static str,
        /// Its value in `path`.
        theirs: String,
        /// Its value in `first`.
        ours: String,
    },
    /// The same shard given twice.
    #[error("shard {index}/{count} is given twice: {first} and {second}; give each shard once")]
    Duplicate {
        /// I.
        index: usize,
        /// N.
        count: usize,
        /// The first file.
        first: String,
        /// The second file.
        second: String,
    },
    /// Shards missing.
    #[error(
        "shards {missing:?} of {count} are missing; run `simulate FILE --shard I/{count}` for them (or wait for their Slurm tasks) and merge all {count}"
    )]
    Missing {
        /// The missing indices.
        missing: Vec<usize>,
        /// N.
        count: usize,
    },
    /// A shard file's runs are not its share of the batch.
    #[error(
        "{path}: shard {index}/{count} should hold runs {expected:?} of the batch, it holds {found}; re-run that shard"
    )]
    WrongRuns {
        /// The file.
        path: String,
        /// I.
        index: usize,
        /// N.
        count: usize,
        /// The runs it should hold.
        expected: Range<usize>,
        /// What it holds.
        found: String,
    },
    /// A shard file changed between merge's two reads.
    #[error("{path} changed while it was being merged; merge again once the shards are complete")]
    Changed {
        /// The file.
        path: String,
    },
    /// A recording is not a shard recording of this batch, or is missing or given twice.
    #[error("{path}: {why}")]
    Recording {
        /// The file (or the list).
        path: String,
        /// What is wrong.
        why: String,
    },
    /// Writing the merged recording failed.
    #[error("the merged recording: {0}")]
    Record(#[from] crate::record::RecordError),
    /// The merged result could not be serialised.
    #[error("cannot serialise the merged result: {0}")]
    Serialise(#[from] serde_json::Error),
}

impl FromStr for ShardSpec {
    type Err = ShardError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |why: &str| ShardError::Spec { given: s.to_owned(), why: why.to_owned() };
        let (i, n) = s.split_once('/').ok_or_else(|| err("no `/`"))?;
        let index: usize = i.trim().parse().map_err(|_| err("I is not a whole number ≥ 0"))?;
        let count: usize = n.trim().parse().map_err(|_| err("N is not a whole number ≥ 1"))?;
        if count == 0 {
            return Err(err("N must be at least 1"));
        }
        if index >= count {
            return Err(err(&format!("I = {index} is not below N = {count}")));
        }
        Ok(ShardSpec { index, count })
    }
}

impl ShardSpec {
    /// The batch indices of this shard in a batch of `total_runs` runs (module doc), refused
    /// when N > T.
    pub fn runs(&self, total_runs: usize) -> Result<Range<usize>, ShardError> {
        if self.count > total_runs {
            return Err(ShardError::TooManyShards { count: self.count, total_runs });
        }
        Ok(shard_range(total_runs, self.index, self.count))
    }
}

/// The runs of shard `index` of `count` in a batch of `total` runs: contiguous and balanced,
/// the first `total mod count` shards one run longer (module doc).
pub fn shard_range(total: usize, index: usize, count: usize) -> Range<usize> {
    let count = count.max(1);
    let (q, r) = (total / count, total % count);
    let start = |i: usize| i * q + i.min(r);
    start(index)..start(index + 1)
}

/// The SHA-256 (hex) of the request's canonical JSON: the request read, then written back
/// compactly (members in their declared order, defaults as read), so the file's layout,
/// member order and whitespace do not change it.
pub fn request_sha256(dto: &SimulateRequestDto) -> Result<String, serde_json::Error> {
    let canonical = serde_json::to_vec(dto)?;
    Ok(hex(&Sha256::digest(&canonical)))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The `shard` member of a shard's result.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardHeader {
    /// I.
    pub index: usize,
    /// N.
    pub count: usize,
    /// SHA-256 of the request's canonical JSON ([`request_sha256`]).
    pub request_sha256: String,
    /// Runs in the whole batch (T).
    pub total_runs: usize,
    /// The studio version that computed the shard.
    pub studio_version: String,
    /// Batch indices of this shard's runs with a NaN or ±∞ among their summary inputs (JSON
    /// carries them as `null`; merge warns that its summary may differ there).
    pub non_finite_runs: Vec<usize>,
}

impl ShardHeader {
    /// The recording id of this shard's recording.
    pub fn recording_id(&self) -> String {
        format!("{}.shard-{}-of-{}", self.request_sha256, self.index, self.count)
    }
}

/// A shard's result as printed: the header, then the result members.
#[derive(Debug, Serialize)]
pub struct ShardOutcome<'a> {
    /// The header.
    pub shard: &'a ShardHeader,
    /// The result of the shard's runs.
    #[serde(flatten)]
    pub outcome: &'a SimulationOutcome,
}

/// A shard result as merge reads it: the runs' text kept as written.
#[derive(Deserialize)]
struct ShardFile<'a> {
    shard: ShardHeader,
    #[serde(borrow)]
    design: &'a RawValue,
    #[serde(borrow)]
    settings: &'a RawValue,
    #[serde(borrow)]
    runs: Vec<&'a RawValue>,
    warnings: Vec<String>,
}

/// The settings members the recording's summary text needs.
#[derive(Deserialize)]
struct SettingsDigest {
    step: f64,
    steps: u64,
    end_time: f64,
}

/// What a merge found, besides the JSON it wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct MergeReport {
    /// The batch's header (shard index 0's).
    pub header: ShardHeader,
    /// The recomputed summary.
    pub summary: Summary,
    /// Runs whose summary inputs were not finite (README: the summary may differ there).
    pub non_finite_runs: Vec<usize>,
}

/// Read `path` into `buf` (emptied first): one buffer serves every shard file, so the text of
/// the shards never piles up in the heap between the runs' digests.
fn read_into(path: &Path, buf: &mut String) -> Result<(), ShardError> {
    use std::io::Read;
    buf.clear();
    let io = |source| ShardError::Io { path: path.display().to_string(), source };
    let mut f = std::fs::File::open(path).map_err(io)?;
    if let Ok(m) = f.metadata() {
        buf.reserve(usize::try_from(m.len()).unwrap_or(0));
    }
    f.read_to_string(buf).map_err(io)?;
    Ok(())
}

fn parse<'a>(path: &Path, text: &'a str) -> Result<ShardFile<'a>, ShardError> {
    serde_json::from_str(text)
        .map_err(|e| ShardError::NotAShard { path: path.display().to_string(), why: e.to_string() })
}

/// The shard files in index order, checked to be the N shards of one batch (module doc).
fn check_set(paths: &[PathBuf], headers: &[ShardHeader]) -> Result<Vec<usize>, ShardError> {
    let (Some(first), Some(h0)) = (paths.first(), headers.first()) else { return Err(ShardError::NoShards) };
    let count = h0.count;
    let mut by_index: Vec<Option<usize>> = vec![None; count];
    for (k, (path, h)) in paths.iter().zip(headers).enumerate() {
        let differs = |what: &'static str, theirs: String, ours: String| ShardError::OtherBatch {
            path: path.display().to_string(),
            first: first.display().to_string(),
            what,
            theirs,
            ours,
        };
        if h.request_sha256 != h0.request_sha256 {
            return Err(differs("request_sha256", h.request_sha256.clone(), h0.request_sha256.clone()));
        }
        if h.count != count {
            return Err(differs("count", h.count.to_string(), count.to_string()));
        }
        if h.total_runs != h0.total_runs {
            return Err(differs("total_runs", h.total_runs.to_string(), h0.total_runs.to_string()));
        }
        if h.studio_version != h0.studio_version {
            return Err(differs("studio_version", h.studio_version.clone(), h0.studio_version.clone()));
        }
        let slot = by_index.get_mut(h.index).ok_or_else(|| ShardError::NotAShard {
            path: path.display().to_string(),
            why: format!("shard index {} is not below its count {count}", h.index),
        })?;
        if let Some(j) = *slot {
            return Err(ShardError::Duplicate {
                index: h.index,
                count,
                first: paths[j].display().to_string(),
                second: path.display().to_string(),
            });
        }
        *slot = Some(k);
    }
    let missing: Vec<usize> = (0..count).filter(|&i| by_index[i].is_none()).collect();
    if !missing.is_empty() {
        return Err(ShardError::Missing { missing, count });
    }
    Ok(by_index.into_iter().flatten().collect())
}

/// Write `value` as serde_json's pretty printer writes it at object depth 1 (every line after
/// the first indented by two spaces).
fn write_nested<W: Write + ?Sized>(out: &mut W, pretty: &str) -> std::io::Result<()> {
    let mut lines = pretty.split('\n');
    if let Some(l) = lines.next() {
        out.write_all(l.as_bytes())?;
    }
    for l in lines {
        out.write_all(b"\n  ")?;
        out.write_all(l.as_bytes())?;
    }
    Ok(())
}

/// Merge the shard results at `paths` (any order) into the result JSON of the whole batch,
/// written to `out` exactly as `simulate` prints it (pretty, one trailing newline). With
/// `recordings = Some((shard recordings, merged path))`, also write the merged recording there
/// first (its path is the result's `recording`). Nothing is written to `out` unless every
/// shard passed the checks.
pub fn merge<W: Write + ?Sized>(
    paths: &[PathBuf],
    recordings: Option<(&[PathBuf], &Path)>,
    out: &mut W,
) -> Result<MergeReport, ShardError> {
    // Pass 1: headers, the runs each shard holds, their summary inputs.
    let mut headers = Vec::with_capacity(paths.len());
    let mut digests_of: Vec<Vec<RunDigest>> = Vec::with_capacity(paths.len());
    let mut head: Option<(String, String, Vec<String>)> = None;
    let mut text = String::new();
    for path in paths {
        read_into(path, &mut text)?;
        let file = parse(path, &text)?;
        let mut digests = Vec::with_capacity(file.runs.len());
        for raw in &file.runs {
            let d: RunDigest = serde_json::from_str(raw.get()).map_err(|e| ShardError::NotAShard {
                path: path.display().to_string(),
                why: format!("a member of `runs`: {e}"),
            })?;
            digests.push(d);
        }
        if head.is_none() {
            head = Some((file.design.get().to_owned(), file.settings.get().to_owned(), file.warnings.clone()));
        }
        headers.push(file.shard);
        digests_of.push(digests);
    }
    let order = check_set(paths, &headers)?;
    let Some((design, settings, warnings)) = head else { return Err(ShardError::NoShards) };
    let h0 = headers[order[0]].clone();
    let mut all: Vec<RunDigest> = Vec::with_capacity(h0.total_runs);
    let mut non_finite_runs = Vec::new();
    for &k in &order {
        let h = &headers[k];
        let expected = shard_range(h.total_runs, h.index, h.count);
        let found: Vec<usize> = digests_of[k].iter().map(|d| d.index).collect();
        if !found.iter().copied().eq(expected.clone()) {
            let found = match (found.first(), found.last()) {
                (Some(a), Some(b)) => format!("{} runs, indices {a}…{b}", found.len()),
                _ => "no runs".to_owned(),
            };
            return Err(ShardError::WrongRuns {
                path: paths[k].display().to_string(),
                index: h.index,
                count: h.count,
                expected,
                found,
            });
        }
        non_finite_runs.extend(h.non_finite_runs.iter().copied());
        all.append(&mut digests_of[k]);
    }
    drop(digests_of);
    let summary = Summary::of(&all);
    let theory_note = crate::sim::theory_note_of(&all);
    drop(all);

    let recording = match recordings {
        Some((rrds, merged)) => {
            let s: SettingsDigest = serde_json::from_str(&settings).map_err(|e| ShardError::NotAShard {
                path: paths[order[0]].display().to_string(),
                why: format!("settings: {e}"),
            })?;
            let markdown = crate::record::summary_markdown_of(&summary, s.step, s.steps, s.end_time, &warnings);
            let ordered = match_recordings(rrds, &h0)?;
            crate::record::merge_rrd(&ordered, &markdown, &h0.request_sha256, merged)?;
            Some(merged.display().to_string())
        }
        None => None,
    };

    // Pass 2: the result, the runs copied from each shard in index order.
    let io = |source| ShardError::Io { path: "stdout".into(), source };
    out.write_all(b"{\n  \"design\": ").map_err(io)?;
    out.write_all(design.as_bytes()).map_err(io)?;
    out.write_all(b",\n  \"settings\": ").map_err(io)?;
    out.write_all(settings.as_bytes()).map_err(io)?;
    out.write_all(b",\n  \"runs\": [").map_err(io)?;
    let mut first = true;
    for &k in &order {
        let path = &paths[k];
        read_into(path, &mut text)?;
        let file = parse(path, &text)?;
        if file.shard != headers[k] || file.runs.len() != shard_range(h0.total_runs, headers[k].index, h0.count).len() {
            return Err(ShardError::Changed { path: path.display().to_string() });
        }
        for raw in &file.runs {
            out.write_all(if first { b"\n    " } else { b",\n    " }).map_err(io)?;
            first = false;
            out.write_all(raw.get().as_bytes()).map_err(io)?;
        }
    }
    out.write_all(if first { b"]" } else { b"\n  ]" }).map_err(io)?;
    out.write_all(b",\n  \"summary\": ").map_err(io)?;
    write_nested(out, &serde_json::to_string_pretty(&summary)?).map_err(io)?;
    out.write_all(b",\n  \"recording\": ").map_err(io)?;
    out.write_all(serde_json::to_string(&recording)?.as_bytes()).map_err(io)?;
    out.write_all(b",\n  \"warnings\": ").map_err(io)?;
    write_nested(out, &serde_json::to_string_pretty(&warnings)?).map_err(io)?;
    out.write_all(b",\n  \"theory_note\": ").map_err(io)?;
    out.write_all(serde_json::to_string(&theory_note)?.as_bytes()).map_err(io)?;
    out.write_all(b"\n}\n").map_err(io)?;
    out.flush().map_err(io)?;
    non_finite_runs.sort_unstable();
    Ok(MergeReport { header: h0, summary, non_finite_runs })
}

/// The shard recordings in shard order, each checked to be a recording of this batch's
/// shard (by its recording id, [`ShardHeader::recording_id`]), every shard once.
fn match_recordings(rrds: &[PathBuf], h0: &ShardHeader) -> Result<Vec<PathBuf>, ShardError> {
    let mut by_index: Vec<Option<PathBuf>> = vec![None; h0.count];
    let prefix = format!("{}.shard-", h0.request_sha256);
    for path in rrds {
        let id = crate::record::recording_id_of(path)?;
        let bad = |why: String| ShardError::Recording { path: path.display().to_string(), why };
        let rest = id.strip_prefix(&prefix).ok_or_else(|| {
            bad(format!(
                "recording id {id:?} is not a shard of this batch ({}.shard-I-of-{}); give the recordings that `simulate --shard I/N --out` wrote with these shards",
                h0.request_sha256, h0.count
            ))
        })?;
        let parsed =
            rest.split_once("-of-").and_then(|(i, n)| Some((i.parse::<usize>().ok()?, n.parse::<usize>().ok()?)));
        let Some((index, count)) = parsed.filter(|&(i, n)| n == h0.count && i < n) else {
            return Err(bad(format!("recording id {id:?} is not one of {} shards", h0.count)));
        };
        if let Some(prev) = &by_index[index] {
            return Err(bad(format!(
                "the recording of shard {index}/{count} is given twice (also {}); give each once",
                prev.display()
            )));
        }
        by_index[index] = Some(path.clone());
    }
    let missing: Vec<usize> = (0..h0.count).filter(|&i| by_index[i].is_none()).collect();
    if !missing.is_empty() {
        return Err(ShardError::Recording {
            path: "--rrd".into(),
            why: format!("the recordings of shards {missing:?} of {} are missing; give one per shard", h0.count),
        });
    }
    Ok(by_index.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_ranges_partition_the_batch_contiguously_and_balanced() {
        for total in 1..40 {
            for count in 1..=total {
                let ranges: Vec<Range<usize>> = (0..count).map(|i| shard_range(total, i, count)).collect();
                assert_eq!(ranges[0].start, 0);
                assert_eq!(ranges[count - 1].end, total);
                for w in ranges.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                }
                let lens: Vec<usize> = ranges.iter().map(|r| r.len()).collect();
                let (lo, hi) = (lens.iter().min().copied(), lens.iter().max().copied());
                assert!(lo >= Some(1) && hi.zip(lo).is_some_and(|(h, l)| h - l <= 1), "{total}/{count}: {lens:?}");
                // The longer shards come first.
                assert!(lens.windows(2).all(|w| w[0] >= w[1]), "{lens:?}");
            }
        }
        // By hand: 10 runs in 3 shards are 4, 3, 3.
        assert_eq!(shard_range(10, 0, 3), 0..4);
        assert_eq!(shard_range(10, 1, 3), 4..7);
        assert_eq!(shard_range(10, 2, 3), 7..10);
    }

    #[test]
    fn shard_spec_parses_i_over_n_and_refuses_the_rest() {
        assert_eq!("2/7".parse::<ShardSpec>().ok(), Some(ShardSpec { index: 2, count: 7 }));
        for bad in ["7/7", "0/0", "1", "a/3", "-1/3", "1/x", ""] {
            let e = bad.parse::<ShardSpec>().expect_err(bad).to_string();
            assert!(e.contains("I/N"), "{bad}: {e}");
        }
        let e = ShardSpec { index: 0, count: 6 }.runs(5).expect_err("6 shards of 5 runs").to_string();
        assert!(e.contains("N ≤ 5"), "{e}");
    }
}
