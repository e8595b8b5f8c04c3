//! `report.md`: the report's blocks as Markdown, plots linked from `plots/`.

use super::content::{unit_rows, Block};
use crate::compare::Comparison;

fn table(head: &[String], rows: &[Vec<String>]) -> String {
    let esc = |s: &str| s.replace('|', "\\|");
    let mut s = format!(
        "| {} |\n",
        head.iter().map(|h| esc(h)).collect::<Vec<_>>().join(" | ")
    );
    s.push_str(&format!("|{}\n", " --- |".repeat(head.len())));
    for r in rows {
        s.push_str(&format!(
            "| {} |\n",
            r.iter().map(|c| esc(c)).collect::<Vec<_>>().join(" | ")
        ));
    }
    s
}

/// The unit table alone (also printed by the CLI).
pub fn unit_table(c: &Comparison) -> String {
    let (h, rows) = unit_rows(c);
    table(&h, &rows)
}

/// Any report's blocks as Markdown; `plots`: (key, caption, relative path).
pub fn render_blocks(blocks: Vec<Block>, plots: &[(String, String, String)]) -> String {
    let mut out = String::new();
    for b in blocks {
        match b {
            Block::Heading(level, text) => {
                out.push_str(&format!("{} {text}\n\n", "#".repeat(level as usize)))
            }
            Block::Para(t) => out.push_str(&format!("{t}\n\n")),
            Block::List(items) => {
                for i in items {
                    out.push_str(&format!("- {i}\n"));
                }
                out.push('\n');
            }
            Block::Table(h, rows) => {
                out.push_str(&table(&h, &rows));
                out.push('\n');
            }
            Block::Image(key, caption) => {
                let path = plots
                    .iter()
                    .find(|(k, _, _)| *k == key)
                    .map_or("", |p| p.2.as_str());
                out.push_str(&format!("![{caption}]({path})\n\n"));
            }
            Block::Interactive(_) => {}
        }
    }
    out
}
