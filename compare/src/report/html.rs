//! `report.html`: the report's blocks as one self-contained HTML file, plots embedded as
//! base64 PNG.

use super::content::Block;
use super::interactive::{self, Figure};
use base64::Engine;

use super::escape_markup as esc;

/// Inline `code` spans as in the Markdown.
fn inline(s: &str) -> String {
    let mut out = String::new();
    for (k, part) in esc(s).split('`').enumerate() {
        if k % 2 == 1 {
            out.push_str(&format!("<code>{part}</code>"));
        } else {
            out.push_str(part);
        }
    }
    out
}

const STYLE: &str = "body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;font-size:0.85em;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}\
td:first-child,th:first-child{text-align:left}tr.fail td{background:#fde8e8}h2{border-bottom:1px solid #ddd;margin-top:2em}\
.verdict-pass{color:#126b12}.verdict-fail{color:#a11}img{max-width:100%;border:1px solid #eee}figure{margin:1em 0}";

/// Any report's blocks as one HTML page; a heading starting `Verdict` is coloured by `good`.
/// `figures` are drawn where their `Interactive` block stands; the PNGs they replace stay as
/// the page's fallback without JavaScript.
pub fn render_blocks(
    title: &str,
    blocks: Vec<Block>,
    plots: &[(String, String, Vec<u8>)],
    figures: &[Figure],
    good: bool,
) -> String {
    let mut out = format!(
        "<!DOCTYPE html>\n<html lang=\"en\" class=\"no-js\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style>\n{}</head><body>\n",
        esc(title),
        if figures.is_empty() { String::new() } else { interactive::head() }
    );
    let both_axes = figures
        .iter()
        .any(|f| f.x_modes.iter().any(|m| m.key == "t") && f.x_modes.iter().any(|m| m.key == "d"));
    let mut switch_shown = false;
    for b in blocks {
        match b {
            Block::Heading(level, text) => {
                let class = if text.starts_with("Verdict") {
                    if good {
                        " class=\"verdict-pass\""
                    } else {
                        " class=\"verdict-fail\""
                    }
                } else {
                    ""
                };
                out.push_str(&format!("<h{level}{class}>{}</h{level}>\n", inline(&text)))
            }
            Block::Para(t) => out.push_str(&format!("<p>{}</p>\n", inline(&t))),
            Block::List(items) => {
                out.push_str("<ul>\n");
                for i in items {
                    out.push_str(&format!("<li>{}</li>\n", inline(&i)));
                }
                out.push_str("</ul>\n");
            }
            Block::Table(h, rows) => {
                out.push_str("<table><thead><tr>");
                for x in &h {
                    out.push_str(&format!("<th>{}</th>", esc(x)));
                }
                out.push_str("</tr></thead><tbody>\n");
                for r in rows {
                    let fail = r
                        .last()
                        .is_some_and(|v| v.starts_with("FAIL") || v == "risk");
                    out.push_str(if fail { "<tr class=\"fail\">" } else { "<tr>" });
                    for x in r {
                        out.push_str(&format!("<td>{}</td>", inline(&x)));
                    }
                    out.push_str("</tr>\n");
                }
                out.push_str("</tbody></table>\n");
            }
            Block::Image(key, caption) => {
                if let Some((_, _, png)) = plots.iter().find(|(k, _, _)| *k == key) {
                    let replaced = figures.iter().any(|f| f.replaces.contains(&key));
                    out.push_str(&format!(
                        "<figure{2}><img{3} alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption></figure>\n",
                        esc(&caption),
                        base64::engine::general_purpose::STANDARD.encode(png),
                        if replaced { " class=\"fallback\"" } else { "" },
                        // a hidden fallback need not hold up the page's load
                        if replaced { " loading=\"lazy\"" } else { "" }
                    ));
                }
            }
            Block::Interactive(key) => {
                if figures.iter().any(|f| f.key == key) {
                    if both_axes && !switch_shown {
                        out.push_str(&interactive::x_mode_switch());
                        switch_shown = true;
                    }
                    out.push_str(&interactive::placeholder(&key));
                }
            }
        }
    }
    if !figures.is_empty() {
        out.push_str(&interactive::scripts(figures));
    }
    out.push_str("</body></html>\n");
    out
}
