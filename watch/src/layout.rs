//! The Foxglove layout `data/foxglove/guidance-watch.json`: the plots a test engineer opens on
//! `watch --foxglove` (or its `--mcap`). Three tabs: every magnet end's margin by side with the
//! speed and the alerts; gaps by frame; currents by frame. Written from the vehicle's names so
//! that it plots exactly the channels [`crate::foxglove_sink`] serves.

use serde_json::{json, Map, Value};

/// A Plot panel of `paths` (`/topic.field`), in Foxglove's layout schema.
fn plot(title: &str, paths: &[String]) -> Value {
    json!({
        "title": title,
        "paths": paths.iter().map(|p| json!({
            "value": p, "enabled": true, "timestampMethod": "receiveTime"
        })).collect::<Vec<_>>(),
        "showXAxisLabels": true,
        "showYAxisLabels": true,
        "showLegend": true,
        "legendDisplay": "left",
        "showPlotValuesInLegend": true,
        "isSynced": true,
        "xAxisVal": "timestamp",
        "followingViewWidth": 30,
    })
}

/// Panels stacked in a mosaic, `direction` "column" (top to bottom) or "row".
fn stack(ids: &[String], direction: &str) -> Value {
    match ids {
        [] => Value::Null,
        [one] => json!(one),
        [first, rest @ ..] => json!({
            "first": first,
            "second": stack(rest, direction),
            "direction": direction,
            "splitPercentage": 100.0 / ids.len() as f64,
        }),
    }
}

/// The layout for a vehicle's `units` (`t1-lf`) and magnet `ends` (`t1-l front`, `t1-l back`).
/// Units are grouped by the frame their name starts with, in the vehicle's order.
pub fn layout(units: &[String], ends: &[[String; 2]]) -> Value {
    let mut config = Map::new();
    let mut add = |id: String, v: Value| {
        config.insert(id.clone(), v);
        id
    };
    let end_topic = |e: &str| format!("/ends/{}", e.replace(' ', "/"));
    let mut by_side: Vec<(String, Vec<String>)> = Vec::new();
    for pair in ends {
        let side = pair[0]
            .split(' ')
            .next()
            .and_then(|m| m.rsplit('-').next())
            .unwrap_or("")
            .to_string();
        let paths = pair.iter().map(|e| format!("{}.margin_mm", end_topic(e)));
        match by_side.iter_mut().find(|(s, _)| *s == side) {
            Some((_, p)) => p.extend(paths),
            None => by_side.push((side, paths.collect())),
        }
    }
    let mut margins: Vec<String> = by_side
        .iter()
        .map(|(side, paths)| {
            let name = match side.as_str() {
                "l" => "left",
                "r" => "right",
                s => s,
            };
            add(
                format!("Plot!margins-{side}"),
                plot(
                    &format!("end margin, {name} magnets (mm; 0 = clearance)"),
                    paths,
                ),
            )
        })
        .collect();
    margins.push(add(
        "Plot!speed".into(),
        plot("speed (km/h)", &["/speed.speed_kmh".to_string()]),
    ));
    let alerts = add(
        "RosOut!alerts".into(),
        json!({"searchTerms": [], "minLogLevel": 1, "topicToRender": "/alerts"}),
    );
    let margins_tab = json!({
        "first": stack(&margins, "column"),
        "second": alerts,
        "direction": "row",
        "splitPercentage": 70,
    });
    let mut frames: Vec<(String, Vec<&String>)> = Vec::new();
    for u in units {
        let frame = u.split('-').next().unwrap_or(u).to_string();
        match frames.iter_mut().find(|(f, _)| *f == frame) {
            Some((_, us)) => us.push(u),
            None => frames.push((frame, vec![u])),
        }
    }
    let mut by_frame = |field: &str, what: &str| -> Value {
        let ids: Vec<String> = frames
            .iter()
            .map(|(frame, us)| {
                let paths: Vec<String> = us.iter().map(|u| format!("/units/{u}.{field}")).collect();
                add(
                    format!("Plot!{field}-{frame}"),
                    plot(&format!("{what}, frame {frame}"), &paths),
                )
            })
            .collect();
        let (top, bottom) = ids.split_at(ids.len().div_ceil(2));
        json!({
            "first": stack(top, "row"),
            "second": stack(bottom, "row"),
            "direction": "column",
            "splitPercentage": 50,
        })
    };
    let gaps_tab = by_frame("gap_mm", "gap at the sensor (mm, offset removed)");
    let currents_tab = by_frame("current_a", "coil current (A)");
    config.insert(
        "Tab!guidance".into(),
        json!({
            "activeTabIdx": 0,
            "tabs": [
                {"title": "end margins", "layout": margins_tab},
                {"title": "gaps by frame", "layout": gaps_tab},
                {"title": "currents by frame", "layout": currents_tab},
            ],
        }),
    );
    json!({
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": "Tab!guidance",
    })
}

/// Every `/topic.field` a layout's panels read, and the Log panels' topics (as `/topic`).
pub fn plotted_paths(layout: &Value) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(config) = layout["configById"].as_object() {
        for v in config.values() {
            for p in v["paths"].as_array().into_iter().flatten() {
                out.extend(p["value"].as_str().map(String::from));
            }
            out.extend(v["topicToRender"].as_str().map(String::from));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use guidance_model::Vehicle;

    fn tr08_layout() -> Value {
        let v = Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        let units: Vec<String> = v.units.iter().map(|u| u.name.clone()).collect();
        let ends: Vec<[String; 2]> = v
            .magnets
            .iter()
            .map(|m| [format!("{} front", m.name), format!("{} back", m.name)])
            .collect();
        layout(&units, &ends)
    }

    /// The shipped file is this module's layout of the shipped vehicle (regenerate with
    /// `GUIDANCE_WRITE_LAYOUT=1 cargo test --workspace --release -- shipped_layout`).
    #[test]
    fn the_shipped_layout_is_the_vehicles() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/foxglove/guidance-watch.json"
        );
        let want = serde_json::to_string_pretty(&tr08_layout()).unwrap() + "\n";
        if std::env::var_os("GUIDANCE_WRITE_LAYOUT").is_some() {
            std::fs::write(path, &want).unwrap();
        }
        let have = std::fs::read_to_string(path).unwrap();
        assert!(
            have == want,
            "{path} is stale: regenerate it (see this test's comment)"
        );
    }

    /// Every end twice (front and back), every unit in one gap and one current plot, by frame
    /// of the vehicle's six magnet frames; the mosaic names only panels that exist.
    #[test]
    fn the_layout_plots_every_end_and_unit_once() {
        let l = tr08_layout();
        let paths = plotted_paths(&l);
        let count = |pre: &str, post: &str| {
            paths
                .iter()
                .filter(|p| p.starts_with(pre) && p.ends_with(post))
                .count()
        };
        assert_eq!(count("/ends/", ".margin_mm"), 24);
        assert_eq!(count("/units/", ".gap_mm"), 24);
        assert_eq!(count("/units/", ".current_a"), 24);
        assert!(paths.contains(&"/ends/t1-l/front.margin_mm".to_string()));
        assert!(paths.contains(&"/units/j3-rb.current_a".to_string()));
        assert!(paths.contains(&"/alerts".to_string()));
        let config = l["configById"].as_object().unwrap();
        let frames = config
            .keys()
            .filter(|k| k.starts_with("Plot!gap_mm-"))
            .count();
        assert_eq!(frames, 6);
        fn ids(v: &Value, out: &mut Vec<String>) {
            match v {
                Value::String(s) => out.push(s.clone()),
                Value::Object(o) => {
                    for k in ["first", "second", "layout"] {
                        if let Some(c) = o.get(k) {
                            ids(c, out);
                        }
                    }
                    for t in o
                        .get("tabs")
                        .and_then(Value::as_array)
                        .into_iter()
                        .flatten()
                    {
                        ids(t, out);
                    }
                }
                _ => {}
            }
        }
        let mut named = Vec::new();
        ids(&l["layout"], &mut named);
        ids(&l["configById"]["Tab!guidance"], &mut named);
        named.sort();
        named.dedup();
        let mut have: Vec<String> = config.keys().cloned().collect();
        have.sort();
        assert_eq!(named, have);
    }
}
