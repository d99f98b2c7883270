//! A closed-loop run from the command line without the Python module (for profiling):
//! `cargo run --release -p memmo-control --example closed_loop -- SCENARIO MODEL FEEDBACK LATENCY DURATION [LIBRARY] [OUT]`
//! e.g. `... -- avoid talos-arm6 riccati measured 4 out/library/talos-arm6-avoid.parquet /tmp/run`.

use memmo_control::{write_run, ClosedLoop, LoopOptions, MemoryLoopOptions, MemorySource, Scenario, ScenarioOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_string());
    let so = ScenarioOptions { kind: arg(1, "reach").parse()?, preset: arg(2, "talos-wb22").parse()?, ..ScenarioOptions::default() };
    let mut so = so;
    let mut lo_pushes = Vec::new();
    if let Ok(g) = std::env::var("GAIT") {
        so.walk.gait = g;
    }
    if let Ok(n) = std::env::var("STEPS") {
        so.walk.steps = n.parse()?;
    }
    if let Ok(g) = std::env::var("COM_GOAL") {
        let v: Vec<f64> = g.split(',').map(|x| x.parse()).collect::<Result<_, _>>()?;
        so.walk.trajectory_free = Some([v[0], v[1]]);
    }
    if let Ok(p) = std::env::var("PUSH") {
        lo_pushes = vec![p.parse()?];
    }
    if let Ok(n) = std::env::var("STAIRS") {
        so.walk.stairs = Some(memmo_control::scenario::StairsOptions { n: n.parse()?, ..Default::default() });
    }
    if let Ok(h) = std::env::var("LANDING") {
        so.walk.landing_height = Some(h.parse()?);
    }
    if let Ok(g) = std::env::var("GAINS") {
        let v: Vec<f64> = g.split(',').map(|x| x.parse()).collect::<Result<_, _>>()?;
        so.walk.contact_gains = if v.len() == 2 { Some([v[0], v[1]]) } else { None };
    }
    let scenario = Scenario::build(&so)?;
    let mut lo = LoopOptions {
        feedback: arg(3, "riccati").parse()?,
        latency: arg(4, "measured").parse()?,
        duration: arg(5, "2").parse()?,
        progress: true,
        pushes: lo_pushes,
        ..LoopOptions::default()
    };
    if let Some(lib) = a.get(6).filter(|s| !s.is_empty() && *s != "-") {
        lo.memory = Some(MemoryLoopOptions::new(if lib.contains(':') && !lib.ends_with(".parquet") {
            MemorySource::Server(lib.clone())
        } else {
            MemorySource::Library(lib.into())
        }));
    }
    if let Ok(t) = std::env::var("PLANT_THREAD") {
        lo.plant_thread = Some(t == "1");
    }
    if let Ok(t) = std::env::var("THREADS") {
        lo.threads = t.parse()?;
    }
    let model = scenario.model.clone();
    let mut cl = ClosedLoop::new(scenario, lo)?;
    let (rec, err) = cl.run();
    let s = cl.summary(&rec, err.as_ref());
    println!("{}", serde_json::to_string_pretty(&s)?);
    if let Some(out) = a.get(7) {
        write_run(std::path::Path::new(out), &rec, &s, &model)?;
    }
    Ok(())
}
