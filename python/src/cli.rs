//! The `memmo` command line (installed as a console script that calls [`cli_main`]).

use clap::{Parser, Subcommand};
use memmo_dynamics as md;
use memmo_dynamics::{Preset, RobotFiles};
use pyo3::prelude::*;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "memmo", version, about = "Whole-body optimal control with a memory of motion")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Build (or resume) a trajectory library with the constrained planner.
    BuildLibrary(crate::library::BuildLibraryArgs),
    /// Query the memory of motion: nearest trajectory refined by FDDP; prints JSON.
    Query(crate::memory::QueryArgs),
    /// The convergence grid of thesis Fig. 7.3: static vs memory warm starts.
    Grid(crate::memory::GridArgs),
    /// A closed-loop experiment: the receding-horizon MPC with its low level (and the memory
    /// of motion) on the MuJoCo plant; writes log.parquet, summary.json and PNG figures.
    Mpc(crate::control::MpcArgs),
    /// The walking MPC of thesis Ch. 5 (Alg. 2) in closed loop on the MuJoCo plant: a gait of
    /// Table 5.3 with foot references; writes log.parquet, summary.json and PNG figures.
    Walk(crate::walk::WalkArgs),
    /// Browser 3-D viewer of a library file, a grid folder or a run folder, served on
    /// 127.0.0.1 (or --export FILE.html: a self-contained page); the Python memmo.view module.
    View {
        /// Library .parquet, grid folder (memmo grid) or run folder (memmo mpc / walk).
        path: PathBuf,
        /// Port on --host (0: any free port).
        #[arg(long, default_value_t = 7000)]
        port: u32,
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1")]
        host: String,
        /// Write a self-contained page instead of serving.
        #[arg(long, value_name = "FILE.html")]
        export: Option<PathBuf>,
        /// Trajectories a library's exported page embeds.
        #[arg(long, default_value_t = 40)]
        embed: usize,
    },
    /// Summarise a model: dimensions, mass, frames, limits, CoM at half_sitting.
    Model {
        /// Preset name: talos-arm6, talos-wb22, talos-legs14 or talos-full.
        preset: String,
        /// Talos URDF (default: the installed example-robot-data).
        #[arg(long, requires = "srdf")]
        urdf: Option<PathBuf>,
        /// Talos SRDF.
        #[arg(long, requires = "urdf")]
        srdf: Option<PathBuf>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn fmt_limit(x: f64) -> String {
    if x.abs() >= 1e300 {
        if x > 0.0 {
            "+inf".into()
        } else {
            "-inf".into()
        }
    } else {
        format!("{x:.4}")
    }
}

fn json_num(x: f64) -> String {
    if x.is_finite() && x.abs() < 1e300 {
        format!("{x}")
    } else {
        "null".into()
    }
}

fn model_summary(preset: &str, urdf: Option<PathBuf>, srdf: Option<PathBuf>, json: bool) -> Result<String, String> {
    let p: Preset = preset.parse().map_err(|e: md::DynamicsError| e.to_string())?;
    let files = match (urdf, srdf) {
        (Some(u), Some(s)) => Some(RobotFiles { urdf: u, srdf: s }),
        _ => None,
    };
    let model = md::load_preset(p, files.as_ref()).map_err(|e| e.to_string())?;
    let mut data = md::Data::new(&model);
    let q0 = model.reference_configuration("half_sitting").map_err(|e| e.to_string())?.clone();
    md::frames_forward_kinematics(&model, &mut data, q0.as_slice()).map_err(|e| e.to_string())?;
    let com = md::center_of_mass(&model, &mut data, q0.as_slice()).map_err(|e| e.to_string())?;
    md::update_frame_placements(&model, &mut data);
    let key_frames = ["gripper_left_joint", "left_sole_link", "right_sole_link"];
    let mut out = String::new();
    if json {
        let joints: Vec<String> = (1..model.njoints())
            .map(|i| {
                let j = &model.joints[i];
                let (lo, hi) = if j.nq() == 1 {
                    (json_num(model.lower_position_limit[j.idx_q]), json_num(model.upper_position_limit[j.idx_q]))
                } else {
                    ("null".into(), "null".into())
                };
                format!(
                    "{{\"name\":\"{}\",\"type\":\"{}\",\"idx_q\":{},\"idx_v\":{},\"lower\":{lo},\"upper\":{hi},\"velocity\":{},\"effort\":{},\"armature\":{}}}",
                    model.names[i],
                    j.kind.short_name(),
                    j.idx_q,
                    j.idx_v,
                    json_num(model.velocity_limit[j.idx_v]),
                    json_num(model.effort_limit[j.idx_v]),
                    json_num(model.armature[j.idx_v])
                )
            })
            .collect();
        let frames: Vec<String> = key_frames
            .iter()
            .filter_map(|n| model.frame_id(n).ok().map(|f| (n, data.o_mf[f].translation)))
            .map(|(n, t)| format!("\"{n}\":[{},{},{}]", t.x, t.y, t.z))
            .collect();
        out.push_str(&format!(
            "{{\"model\":\"{}\",\"nq\":{},\"nv\":{},\"njoints\":{},\"nframes\":{},\"free_flyer\":{},\"total_mass\":{},\"com_half_sitting\":[{},{},{}],\"frames_half_sitting\":{{{}}},\"joints\":[{}]}}",
            p.name(),
            model.nq,
            model.nv,
            model.njoints(),
            model.nframes(),
            model.has_free_flyer(),
            model.total_mass(),
            com.x,
            com.y,
            com.z,
            frames.join(","),
            joints.join(",")
        ));
        return Ok(out);
    }
    let nu = if model.has_free_flyer() { model.nv - 6 } else { model.nv };
    out.push_str(&format!("model {}\n", p.name()));
    out.push_str(&format!(
        "  nq / nv / nu     {} / {} / {}{}\n",
        model.nq,
        model.nv,
        nu,
        if model.has_free_flyer() { "  (free flyer)" } else { "  (fixed base)" }
    ));
    out.push_str(&format!("  joints           {} (+ universe)\n", model.njoints() - 1));
    out.push_str(&format!("  frames           {}\n", model.nframes()));
    out.push_str(&format!("  total mass       {:.4} kg\n", model.total_mass()));
    out.push_str(&format!("  CoM half_sitting [{:.5}, {:.5}, {:.5}] m (world)\n", com.x, com.y, com.z));
    for n in key_frames {
        if let Ok(f) = model.frame_id(n) {
            let t = data.o_mf[f].translation;
            out.push_str(&format!("  {:<16} [{:.5}, {:.5}, {:.5}] m (frame {f})\n", n, t.x, t.y, t.z));
        }
    }
    out.push_str(&format!(
        "\n  {:>3}  {:<20} {:<20} {:>10} {:>10} {:>9} {:>9} {:>8} {:>10}\n",
        "id", "joint", "type", "lower", "upper", "velocity", "effort", "armature", "q_half_sit"
    ));
    for i in 1..model.njoints() {
        let j = &model.joints[i];
        let (lo, hi, qh) = if j.nq() == 1 {
            (fmt_limit(model.lower_position_limit[j.idx_q]), fmt_limit(model.upper_position_limit[j.idx_q]), format!("{:.4}", q0[j.idx_q]))
        } else {
            ("-".into(), "-".into(), "-".into())
        };
        out.push_str(&format!(
            "  {:>3}  {:<20} {:<20} {:>10} {:>10} {:>9} {:>9} {:>8.3} {:>10}\n",
            i,
            model.names[i],
            j.kind.short_name().trim_start_matches("JointModel"),
            lo,
            hi,
            fmt_limit(model.velocity_limit[j.idx_v]),
            fmt_limit(model.effort_limit[j.idx_v]),
            model.armature[j.idx_v],
            qh
        ));
    }
    Ok(out)
}

/// Entry point of the `memmo` console script: parses `argv` (program name first), runs the
/// command and returns the process exit code.
#[pyfunction]
pub fn cli_main(py: Python<'_>, argv: Vec<String>) -> i32 {
    let cli = match Cli::try_parse_from(&argv) {
        Ok(c) => c,
        Err(e) => {
            if !e.use_stderr() {
                let _ = e.print();
                return 0;
            }
            // bad arguments: one line
            let msg = e.to_string();
            eprintln!("memmo: {}", msg.lines().find(|l| !l.trim().is_empty()).unwrap_or("bad arguments"));
            return 2;
        }
    };
    // clap waives a requirement on an argument that conflicts with one present (--server
    // conflicts with --library), so `requires = "server"` alone lets `--library-name` pass.
    if let Command::Query(a) = &cli.command {
        if a.library_name.is_some() && a.server.is_none() {
            eprintln!("memmo: error: the argument '--library-name <LIBRARY_NAME>' requires '--server <SERVER>'");
            return 2;
        }
    }
    if let Command::View { path, port, host, export, embed } = &cli.command {
        let mut args = vec![path.display().to_string(), "--port".into(), port.to_string(), "--host".into(), host.clone()];
        args.extend(["--embed".into(), embed.to_string()]);
        if let Some(e) = export {
            args.extend(["--export".into(), e.display().to_string()]);
        }
        let code = py.import("memmo.view").and_then(|m| m.call_method1("main", (args,))).and_then(|c| c.extract::<i32>());
        return code.unwrap_or_else(|e| {
            eprintln!("memmo: error: {}", e.to_string().lines().next().unwrap_or("the viewer failed"));
            1
        });
    }
    let result = match cli.command {
        Command::View { .. } => unreachable!(),
        Command::BuildLibrary(a) => crate::library::run_cli(py, a),
        Command::Query(a) => crate::memory::run_query_cli(py, a),
        Command::Grid(a) => crate::memory::run_grid_cli(py, a),
        Command::Mpc(a) => crate::control::run_mpc_cli(py, a),
        Command::Walk(a) => crate::walk::run_walk_cli(py, a),
        Command::Model { preset, urdf, srdf, json } => py.detach(|| model_summary(&preset, urdf, srdf, json)),
    };
    match result {
        Ok(text) => {
            print!("{text}");
            if !text.ends_with('\n') {
                println!();
            }
            0
        }
        Err(e) => {
            eprintln!("memmo: error: {}", e.lines().next().unwrap_or("unknown error"));
            1
        }
    }
}
