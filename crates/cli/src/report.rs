//! Report formatting: progress lines, table rows, the summaries.

use std::io::{IsTerminal, Write};
use std::time::Instant;

use universal6d_eval::records::TimingsRecord;
use universal6d_eval::{
    AccuracyTable, COLUMNS, EXTRA_COLUMNS, FLIP_DEG, IouMode, Merged, ObjectResult,
};
use universal6d_pipeline::{ForwardUnit, STAGES, Timings, UNIT_INPUT_PX, stage_ms};

use crate::rows::{Row, Tally};
use crate::runner::Evaluation;

/// Prints a progress line (rewritten in place on a terminal, every 10 % otherwise).
pub(crate) struct Progress {
    total: usize,
    start: Instant,
    tty: bool,
}

impl Progress {
    pub(crate) fn new(total: usize) -> Self {
        Self {
            total,
            start: Instant::now(),
            tty: std::io::stderr().is_terminal(),
        }
    }

    pub(crate) fn tick(&self, done: usize, what: &str) {
        let step = (self.total / 10).max(1);
        if !self.tty && !done.is_multiple_of(step) && done != self.total {
            return;
        }
        let el = self.start.elapsed().as_secs_f64();
        let eta = if done > 0 {
            el / done as f64 * (self.total - done) as f64
        } else {
            0.0
        };
        let end = if self.tty { "\r" } else { "\n" };
        eprint!(
            "[{done}/{}] {what} elapsed {el:.0} s, eta {eta:.0} s   {end}",
            self.total
        );
        let _ = std::io::stderr().flush();
    }
}

pub(crate) fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub(crate) fn fmt_row(label: &str, table: &AccuracyTable, extra: &str) -> String {
    format!(
        "| {label} | {} | {} | {} |{extra}\n",
        table.per_category.values().map(|(n, _)| n).sum::<usize>(),
        table
            .mean
            .iter()
            .map(|v| format!("{v:.1}"))
            .collect::<Vec<_>>()
            .join(" | "),
        table.extra_cells()
    )
}

pub(crate) fn table_header(first: &str, more: &[&str]) -> String {
    let cols: Vec<&str> = COLUMNS.iter().chain(&EXTRA_COLUMNS).copied().collect();
    format!(
        "| {first} | n | {}{} |\n|---|---|{}\n",
        cols.join(" | "),
        more.iter().map(|m| format!(" | {m}")).collect::<String>(),
        "---|".repeat(cols.len() + more.len())
    )
}

pub(crate) const EMPTY: &Tally = &Tally {
    results: Vec::new(),
    timings: Vec::new(),
    failures: 0,
    ids: Vec::new(),
};

pub(crate) fn summary(
    baseline: &[ObjectResult],
    rows: &[Row],
    main_row: usize,
    p: usize,
    unit: &ForwardUnit,
) -> String {
    let mut s = table_header(
        "method",
        &["failed", "features ms", "other ms", "units/object"],
    );
    s += &fmt_row(
        "trivial baseline",
        &AccuracyTable::new(baseline, IouMode::Corrected),
        " | | | |",
    );
    for r in rows {
        let t = r.tally(p).unwrap_or(EMPTY);
        let n = t.timings.len().max(1) as f64;
        let f = t.timings.iter().map(|t| t.features_ms).sum::<f64>() / n;
        let o = t.timings.iter().map(|t| t.other_ms()).sum::<f64>() / n;
        let u = unit.units(f + o);
        s += &fmt_row(
            &r.label,
            &AccuracyTable::new(&t.results, IouMode::Corrected),
            &format!(" {} | {f:.0} | {o:.0} | {u:.2} |", t.failures),
        );
    }
    s += &legend("");
    if let Some(main) = rows.get(main_row) {
        let mt = main.tally(p).unwrap_or(EMPTY);
        s += &per_category(baseline, &main.label, &mt.results);
        s += &stage_table(&main.label, &mt.timings, unit);
    }
    s
}

/// The note under a summary table (`extra` appended inside it).
fn legend(extra: &str) -> String {
    format!(
        "\n(mean over categories; {}; flip: rotation error above {FLIP_DEG}°; mug handle°: median full rotation error of mugs whose handle is visible{extra})\n",
        IouMode::Corrected
    )
}

/// The baseline's and a method's per-category tables.
fn per_category(baseline: &[ObjectResult], label: &str, results: &[ObjectResult]) -> String {
    format!(
        "\ntrivial baseline per category:\n{}\n{label} per category:\n{}",
        AccuracyTable::new(baseline, IouMode::Corrected).to_markdown("category"),
        AccuracyTable::new(results, IouMode::Corrected).to_markdown("category")
    )
}

/// The mean time per object of each stage, in milliseconds and in units of
/// one forward (`unit`), as a table.
pub(crate) fn stage_table(label: &str, timings: &[Timings], unit: &ForwardUnit) -> String {
    let per_object: Vec<([f64; 8], f64)> = timings.iter().map(|t| (stage_ms(t), unit.ms)).collect();
    stage_rows(
        &format!(
            "{label}, {} objects; units: forwards of {} at {UNIT_INPUT_PX} px, {:.1} ms each",
            timings.len(),
            unit.backend,
            unit.ms
        ),
        &per_object,
    )
}

/// The stage table of objects timed against possibly different units:
/// each object's stage times (see [`stage_ms`]) and the milliseconds of one
/// forward in the run that timed it.
pub(crate) fn stage_rows(what: &str, per_object: &[([f64; 8], f64)]) -> String {
    let n = per_object.len().max(1) as f64;
    let (mut ms, mut units) = ([0.0; 8], [0.0; 8]);
    for (stages, unit_ms) in per_object {
        for (k, v) in stages.iter().enumerate() {
            ms[k] += v / n;
            units[k] += v / unit_ms / n;
        }
    }
    let mut s = format!("\ntime per object ({what}):\n| stage | ms | units |\n|---|---|---|\n");
    for ((name, ms), u) in STAGES.iter().zip(ms).zip(units) {
        s += &format!("| {name} | {ms:.0} | {u:.2} |\n");
    }
    s
}

/// One row per perturbation for the baseline and the main row, then both
/// pooled over the perturbations.
pub(crate) fn perturbation_summary(ev: &Evaluation<'_>) -> String {
    let main = &ev.rows[ev.main_row];
    let per: Vec<(String, &[ObjectResult], &[ObjectResult])> = ev
        .perturbations
        .iter()
        .enumerate()
        .map(|(p, pert)| {
            let m: &[ObjectResult] = &main.tally(p).unwrap_or(EMPTY).results;
            (pert.to_string(), ev.baseline[p].as_slice(), m)
        })
        .collect();
    perturbation_rows(&main.label, &per)
}

/// The per-perturbation rows of `method`: per perturbation its name, the
/// baseline's results and the method's.
pub(crate) fn perturbation_rows(
    method: &str,
    per: &[(String, &[ObjectResult], &[ObjectResult])],
) -> String {
    let mut s = format!(
        "\nper perturbation ({method}; baseline first):\n{}",
        table_header("perturbation", &[])
    );
    let (mut all_b, mut all_m) = (Vec::new(), Vec::new());
    for (pert, b, m) in per {
        s += &fmt_row(
            &format!("{pert}, trivial baseline"),
            &AccuracyTable::new(b, IouMode::Corrected),
            "",
        );
        s += &fmt_row(pert, &AccuracyTable::new(m, IouMode::Corrected), "");
        all_b.extend(b.iter().cloned());
        all_m.extend(m.iter().cloned());
    }
    s += &fmt_row(
        "pooled, trivial baseline",
        &AccuracyTable::new(&all_b, IouMode::Corrected),
        "",
    );
    s += &fmt_row(
        "**pooled**",
        &AccuracyTable::new(&all_m, IouMode::Corrected),
        "",
    );
    s += &format!(
        "\npooled per category:\n{}",
        AccuracyTable::new(&all_m, IouMode::Corrected).to_markdown("category")
    );
    s
}

/// The tables of merged output folders: per perturbation, the baseline
/// and the method with their per-category tables; then the
/// per-perturbation rows (when there are several); then the sources (the
/// folders and shards), the missing and duplicated objects, and the time
/// per object last (from the files: each
/// object in units of the forward timed by the run that wrote it).
pub(crate) fn merged_summary(merged: &[Merged]) -> String {
    let mut s = String::new();
    for m in merged {
        s += &format!(
            "{}, {} objects, {}\n\n",
            m.run.dataset,
            m.ids.len(),
            m.perturbation,
        );
        s += &table_header("method", &["failed", "missing"]);
        s += &fmt_row(
            "trivial baseline",
            &AccuracyTable::new(&m.baseline, IouMode::Corrected),
            " | |",
        );
        s += &fmt_row(
            &m.run.method,
            &AccuracyTable::new(&m.results, IouMode::Corrected),
            &format!(" {} | {} |", m.failures, m.missing.len()),
        );
        s += &legend("; missing objects count as misses");
        s += &per_category(&m.baseline, &m.run.method, &m.results);
        s += "\n";
    }
    if merged.len() > 1 {
        let per: Vec<(String, &[ObjectResult], &[ObjectResult])> = merged
            .iter()
            .map(|m| {
                (
                    m.perturbation.clone(),
                    m.baseline.as_slice(),
                    m.results.as_slice(),
                )
            })
            .collect();
        s += &perturbation_rows(&merged[0].run.method, &per);
    }
    s += "\nsources:\n";
    for m in merged {
        s += &format!(
            "  {}: {} folder{} (shards {}): {}\n",
            m.perturbation,
            m.folders.len(),
            if m.folders.len() == 1 { "" } else { "s" },
            m.shards.join(", "),
            m.folders
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for m in merged {
        let shown = |ids: &[String]| {
            let mut t = ids.iter().take(10).cloned().collect::<Vec<_>>().join(", ");
            if ids.len() > 10 {
                t += &format!(", ... ({} more)", ids.len() - 10);
            }
            t
        };
        if !m.missing.is_empty() {
            s += &format!(
                "\n{}: {} object(s) have no estimate file in any folder (a shard not run, or not finished): {}\n",
                m.perturbation,
                m.missing.len(),
                shown(&m.missing)
            );
        }
        if !m.duplicates.is_empty() {
            let ids: Vec<String> = m.duplicates.iter().map(|(id, _)| id.clone()).collect();
            let (id, dirs) = &m.duplicates[0];
            s += &format!(
                "\n{}: {} object(s) have an estimate in more than one folder (the first folder's is used; e.g. {id} in {}): {}\n",
                m.perturbation,
                ids.len(),
                dirs.iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(" and "),
                shown(&ids)
            );
        }
    }
    for m in merged {
        let per_object: Vec<([f64; 8], f64)> = m
            .timings
            .iter()
            .map(|(t, unit_ms)| (stage_ms(&timings(t)), *unit_ms))
            .collect();
        s += &stage_rows(
            &format!(
                "{}, {}, {} objects; units: forwards of {} at {UNIT_INPUT_PX} px, each object in its own run's unit",
                m.run.method,
                m.perturbation,
                per_object.len(),
                m.run.unit_backend
            ),
            &per_object,
        );
    }
    s
}

/// The pipeline's timings of a stored record.
fn timings(r: &TimingsRecord) -> Timings {
    let mut t = Timings::default();
    t.features_ms = r.features;
    t.render_ms = r.render;
    t.correspond_ms = r.correspond;
    t.ransac_ms = r.ransac;
    t.scoring_ms = r.scoring;
    t.refine_ms = r.refine;
    t.total_ms = r.total;
    t
}

/// Per-object errors of the main row under perturbation `p`.
pub(crate) fn per_object_lines(main: &Row, p: usize) -> String {
    let mut s = format!("\nper object ({}):\n", main.label);
    let t = main.tally(p).unwrap_or(EMPTY);
    for (id, r) in t.ids.iter().zip(&t.results) {
        let handle = r
            .handle_rot_deg
            .map_or(String::new(), |h| format!("  handle-aware {h:.1} deg"));
        s += &format!(
            "  {id:<24} {:<7} rotation {:>6.1} deg (up {:>5.1})  translation {:>5.1} cm  3D IoU {:.2}{handle}\n",
            r.category.name(),
            r.rot_deg,
            r.up_deg,
            r.trans_cm,
            r.iou
        );
    }
    s
}
