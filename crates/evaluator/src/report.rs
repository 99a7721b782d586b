//! Writing the report folder: `metrics.json`, `table.md`, `trajectories.jsonl`, the PNG plots
//! and a self-contained `index.html` (plots inlined as base64 PNG, no external resource) —
//! built in a temporary folder beside the target and renamed over it, so a failed evaluation
//! never leaves a partial report.
//!
//! A report folder carries the marker file [`REPORT_MARKER`]; `--out DIR` replaces an existing
//! DIR only when it is empty or carries the marker ([`check_out_dir`]), so a mistyped `--out runs`
//! or `--out data` is an error, never a deletion.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{EvalError, Result, io_err};
use crate::summary::{Report, markdown_table};

/// Marker file the evaluator writes into every report folder; only a folder carrying it (or an
/// empty one) may be replaced by a new report.
pub const REPORT_MARKER: &str = ".socnav-report";

/// Whether `out` may receive a report: it does not exist, or it is a folder (not a symbolic
/// link) that is empty or carries [`REPORT_MARKER`]. Anything else is an [`EvalError::Out`]
/// naming the folder and the reason; nothing is touched.
pub fn check_out_dir(out: &Path) -> Result<()> {
    let refuse = |reason: String| EvalError::Out {
        path: out.to_path_buf(),
        reason,
    };
    let meta = match std::fs::symlink_metadata(out) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(out)(e)),
    };
    if meta.file_type().is_symlink() {
        return Err(refuse(
            "is a symbolic link; refusing to replace it (name a plain folder)".into(),
        ));
    }
    if !meta.is_dir() {
        return Err(refuse(
            "exists and is not a folder; refusing to replace it".into(),
        ));
    }
    if out.join(REPORT_MARKER).is_file() {
        return Ok(());
    }
    let mut entries = std::fs::read_dir(out).map_err(io_err(out))?;
    if entries.next().is_none() {
        return Ok(());
    }
    Err(refuse(format!(
        "exists, is not empty and is not an evaluator report (no {REPORT_MARKER} marker); \
         refusing to replace it (choose another --out or remove the folder yourself)"
    )))
}

/// One file of the report.
#[derive(Debug, Clone)]
pub struct Plot {
    /// File name (`encounter_counts.png`, `video_0.gif`, …); its extension sets the type.
    pub file: String,
    /// Heading in the HTML report.
    pub title: String,
    /// One-sentence caption.
    pub caption: String,
    /// The file's bytes (PNG, or GIF for episode videos).
    pub bytes: Vec<u8>,
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(data: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= c.len() {
                out.push(T[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Markdown table rows → an HTML table (the report's tables come from `table.md`'s text, so
/// the two never disagree).
fn md_to_html(md: &str) -> String {
    let mut html = String::new();
    let mut in_table = false;
    for line in md.lines() {
        let l = line.trim();
        if l.starts_with('|') {
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            if cells
                .iter()
                .all(|c| c.chars().all(|ch| ch == '-' || ch == ':'))
            {
                continue;
            }
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                html.push_str("<table>\n");
                in_table = true;
            }
            html.push_str("<tr>");
            for c in cells {
                let _ = write!(html, "<{tag}>{}</{tag}>", esc(c));
            }
            html.push_str("</tr>\n");
        } else {
            if in_table {
                html.push_str("</table>\n");
                in_table = false;
            }
            if let Some(h) = l.strip_prefix("## ") {
                let _ = writeln!(html, "<h2>{}</h2>", esc(h));
            } else if !l.is_empty() {
                let _ = writeln!(html, "<p>{}</p>", esc(l));
            }
        }
    }
    if in_table {
        html.push_str("</table>\n");
    }
    html
}

/// The self-contained HTML page.
pub fn index_html(report: &Report, table_md: &str, plots: &[Plot]) -> String {
    let mut h = String::new();
    h.push_str(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>socnav evaluation report</title>\n<style>\n\
         body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:2em auto;max-width:1100px;padding:0 1em;color:#222}\n\
         table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:14px}\n\
         th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}\n\
         th{background:#f0f3f7}td:first-child,td:nth-child(2),th:first-child,th:nth-child(2){text-align:left}\n\
         figure{margin:1em 0 2em}figure img{max-width:100%;border:1px solid #ddd}\n\
         figcaption{font-size:13px;color:#555;margin-top:.3em}\n\
         code{background:#f4f4f4;padding:1px 4px}dl{font-size:14px}dt{font-weight:600}\n\
         </style>\n</head>\n<body id=\"socnav-report\">\n<h1>socnav evaluation report</h1>\n",
    );
    let _ = writeln!(
        h,
        "<p>Dataset <code>{}</code>, split <code>{}</code>: {} episodes per run ({} rejected by \
         navmesh validation), seeds {:?}, people {}. Encounter protocol: D<sub>max</sub> {} m, \
         &Theta;<sub>max</sub> {}&deg;, T<sub>front</sub> {}, T<sub>min</sub> {}, T<sub>blind</sub> {}, \
         slack {:.2}&pi;, d<sub>diff</sub> &gt; {} m.</p>",
        esc(&report.dataset),
        esc(&report.split),
        report.episodes_per_run,
        report.rejected_episodes,
        report.seeds,
        if report.resample_people {
            "resampled per seed"
        } else {
            "as stored in the episodes"
        },
        report.encounter_config.d_max_m,
        report.encounter_config.theta_max_deg,
        report.encounter_config.t_front,
        report.encounter_config.t_min,
        report.encounter_config.t_blind,
        report.encounter_config.slack_rad / std::f32::consts::PI,
        report.encounter_config.d_diff_m,
    );
    h.push_str("<dl>\n");
    for a in &report.agents {
        let _ = writeln!(
            h,
            "<dt>{}</dt><dd>{}{}; visibility from {}</dd>",
            esc(&a.name),
            esc(&a.kind),
            a.checkpoint
                .as_deref()
                .map(|c| format!(" <code>{}</code>", esc(c)))
                .unwrap_or_default(),
            match a.visibility.as_str() {
                "mask" => "the rendered person mask".to_string(),
                "line_of_sight_fov" => "line of sight + field of view".to_string(),
                other => esc(other),
            }
        );
    }
    h.push_str("</dl>\n");
    h.push_str(&md_to_html(table_md));
    h.push_str("<h2>Plots</h2>\n");
    for p in plots {
        let (mime, class) = if p.file.ends_with(".gif") {
            ("image/gif", " class=\"video\"")
        } else {
            ("image/png", "")
        };
        let _ = writeln!(
            h,
            "<figure><h3>{}</h3><img{class} alt=\"{}\" src=\"data:{mime};base64,{}\"><figcaption>{} \
             (<code>{}</code>)</figcaption></figure>",
            esc(&p.title),
            esc(&p.title),
            base64(&p.bytes),
            esc(&p.caption),
            esc(&p.file)
        );
    }
    h.push_str(
        "<p>Files: <code>metrics.json</code> (every number: per run, mean &plusmn; std over runs, \
         and pooled over episodes with 95 % intervals, by goal distance), \
         <code>table.md</code>, <code>trajectories.jsonl</code> (the logs, schema in \
         docs/TRAJECTORY_SCHEMA.md).</p>\n\
         <script>\n\
         // frames of a base64 GIF, counted by walking its blocks (image descriptors 0x2C)\n\
         function gifFrames(src) {\n\
           var b = atob(src.slice(src.indexOf(',') + 1)), i = 13, n = 0;\n\
           if (b.slice(0, 3) !== 'GIF') { return 0; }\n\
           var f = b.charCodeAt(10); if (f & 128) { i += 3 << ((f & 7) + 1); }\n\
           var skip = function () { while (i < b.length && b.charCodeAt(i) !== 0) { i += b.charCodeAt(i) + 1; } i++; };\n\
           while (i < b.length) {\n\
             var c = b.charCodeAt(i);\n\
             if (c === 0x21) { i += 2; skip(); }\n\
             else if (c === 0x2C) { n++; var g = b.charCodeAt(i + 9); i += 10; if (g & 128) { i += 3 << ((g & 7) + 1); } i++; skip(); }\n\
             else { break; }\n\
           }\n\
           return n;\n\
         }\n\
         window.addEventListener('load', function () {\n\
         var imgs = document.images, bad = 0, frames = [];\n\
         for (var i = 0; i < imgs.length; i++) {\n\
           if (!imgs[i].complete || imgs[i].naturalWidth === 0) { bad++; }\n\
           if (imgs[i].className === 'video') { var k = gifFrames(imgs[i].src); frames.push(k); if (k < 2) { bad++; } }\n\
         }\n\
         document.body.setAttribute('data-video-frames', frames.join(','));\n\
         document.body.setAttribute('data-images', bad === 0 ? 'ok' : 'broken');\n\
         if (bad > 0) { console.error(bad + ' report image(s) failed to decode or to animate'); }\n\
         });\n</script>\n</body>\n</html>\n",
    );
    h
}

/// Writes the whole report into `out` atomically. `logs` streams `trajectories.jsonl`.
/// An existing `out` is replaced only when [`check_out_dir`] allows it (checked again just
/// before the swap).
pub fn write_report(
    out: &Path,
    report: &Report,
    plots: &[Plot],
    logs: &mut dyn Iterator<Item = &encounters::EpisodeLog>,
) -> Result<()> {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    check_out_dir(out)?;
    std::fs::create_dir_all(&parent).map_err(io_err(&parent))?;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| EvalError::Config(format!("--out {}: not a folder name", out.display())))?;
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = (|| -> Result<()> {
        std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
        let put = |file: &str, bytes: &[u8]| -> Result<()> {
            let p = tmp.join(file);
            std::fs::write(&p, bytes).map_err(io_err(&p))
        };
        put(
            REPORT_MARKER,
            format!(
                "socnav evaluator report ({}); the evaluator may replace this folder\n",
                report.schema
            )
            .as_bytes(),
        )?;
        let json = serde_json::to_string_pretty(report)?;
        put("metrics.json", json.as_bytes())?;
        let table = markdown_table(report);
        put("table.md", table.as_bytes())?;
        for p in plots {
            put(&p.file, &p.bytes)?;
        }
        put("index.html", index_html(report, &table, plots).as_bytes())?;
        let tp = tmp.join("trajectories.jsonl");
        let f = std::fs::File::create(&tp).map_err(io_err(&tp))?;
        let mut w = BufWriter::new(f);
        for log in logs {
            encounters::write_episode(&mut w, log)?;
        }
        w.flush().map_err(io_err(&tp))?;
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // Swap the new folder in: old → backup, new → out, drop the backup. The check runs again
    // here: the evaluation may have run for hours since the first one.
    if let Err(e) = check_out_dir(out) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let backup = parent.join(format!(".{name}.old-{}", std::process::id()));
    let had_old = out.exists();
    if had_old {
        std::fs::rename(out, &backup).map_err(io_err(out))?;
    }
    if let Err(e) = std::fs::rename(&tmp, out) {
        if had_old {
            let _ = std::fs::rename(&backup, out);
        }
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(io_err(out)(e));
    }
    if had_old {
        let _ = std::fs::remove_dir_all(&backup);
    }
    Ok(())
}
