//! Model loading with options (free flyer, SRDF, locked joints) and the Talos presets of the
//! thesis (SPEC section 3), located through the installed example-robot-data package.

use crate::error::{DynamicsError, Result};
use crate::model::Model;
use crate::reduce::build_reduced_model;
use crate::srdf::{load_reference_configurations, load_rotor_parameters};
use crate::urdf::model_from_urdf_str;
use std::path::{Path, PathBuf};

/// How to build a model from robot description files.
#[derive(Clone, Debug, Default)]
pub struct ModelOptions {
    /// Attach the root link with a free-flyer joint.
    pub free_flyer: bool,
    /// SRDF with reference configurations and rotor parameters.
    pub srdf: Option<PathBuf>,
    /// Joints to lock (by name) at the reference configuration.
    pub locked_joints: Vec<String>,
    /// Reference configuration used to lock joints (default `half_sitting`).
    pub reference: Option<String>,
    /// Bounds for the free-flyer configuration entries (`-b..b` on all 7), if set.
    pub free_flyer_bounds: Option<f64>,
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| DynamicsError::Io { path: path.display().to_string(), reason: e.to_string() })
}

/// Builds a model from a URDF file and options.
pub fn load_model(urdf: &Path, opts: &ModelOptions) -> Result<Model> {
    let mut model = model_from_urdf_str(&read(urdf)?, opts.free_flyer)?;
    if let Some(srdf) = &opts.srdf {
        let text = read(srdf)?;
        load_reference_configurations(&mut model, &text)?;
        load_rotor_parameters(&mut model, &text)?;
    }
    if let (Some(b), true) = (opts.free_flyer_bounds, opts.free_flyer) {
        for k in 0..7 {
            model.lower_position_limit[k] = -b;
            model.upper_position_limit[k] = b;
        }
    }
    if opts.locked_joints.is_empty() {
        return Ok(model);
    }
    let reference = opts.reference.as_deref().unwrap_or("half_sitting");
    let q = if model.reference_configurations.contains_key(reference) {
        model.reference_configuration(reference)?.clone()
    } else if reference == "neutral" {
        crate::config::neutral(&model)
    } else {
        return Err(DynamicsError::UnknownConfiguration(reference.into()));
    };
    let ids = opts.locked_joints.iter().map(|n| model.joint_id(n)).collect::<Result<Vec<_>>>()?;
    build_reduced_model(&model, &ids, q.as_slice())
}

/// The models of the thesis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// Fixed base, torso 1-2 and left arm 1-4 (nq = nv = 6).
    TalosArm6,
    /// Free flyer, legs, torso and both arms 1-4 (nq 29, nv 28).
    TalosWb22,
    /// Free flyer, legs and torso (nq 21, nv 20).
    TalosLegs14,
    /// The whole Talos with a free flyer.
    TalosFull,
}

impl std::str::FromStr for Preset {
    type Err = DynamicsError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "talos-arm6" => Ok(Preset::TalosArm6),
            "talos-wb22" => Ok(Preset::TalosWb22),
            "talos-legs14" => Ok(Preset::TalosLegs14),
            "talos-full" => Ok(Preset::TalosFull),
            _ => Err(DynamicsError::UnknownPreset(s.into())),
        }
    }
}

impl Preset {
    /// The preset's name.
    pub fn name(&self) -> &'static str {
        match self {
            Preset::TalosArm6 => "talos-arm6",
            Preset::TalosWb22 => "talos-wb22",
            Preset::TalosLegs14 => "talos-legs14",
            Preset::TalosFull => "talos-full",
        }
    }

    /// Joints kept active (every other one is locked at `half_sitting`); `None` keeps all.
    pub fn active_joints(&self) -> Option<Vec<String>> {
        let legs = ["left", "right"].iter().flat_map(|s| (1..=6).map(move |i| format!("leg_{s}_{i}_joint")));
        let torso = (1..=2).map(|i| format!("torso_{i}_joint"));
        let arm = |side: &'static str| (1..=4).map(move |i| format!("arm_{side}_{i}_joint"));
        match self {
            Preset::TalosArm6 => Some(torso.chain(arm("left")).collect()),
            Preset::TalosWb22 => Some(legs.chain(torso).chain(arm("left")).chain(arm("right")).collect()),
            Preset::TalosLegs14 => Some(legs.chain(torso).collect()),
            Preset::TalosFull => None,
        }
    }

    /// True for the free-flyer presets.
    pub fn free_flyer(&self) -> bool {
        !matches!(self, Preset::TalosArm6)
    }
}

/// Paths of the Talos description files.
#[derive(Clone, Debug)]
pub struct RobotFiles {
    /// `talos_reduced.urdf`.
    pub urdf: PathBuf,
    /// `talos.srdf`.
    pub srdf: PathBuf,
}

impl RobotFiles {
    /// Talos files under an example-robot-data `robots` folder.
    pub fn talos_in(robots: &Path) -> Self {
        RobotFiles { urdf: robots.join("talos_data/robots/talos_reduced.urdf"), srdf: robots.join("talos_data/srdf/talos.srdf") }
    }

    /// Locates the installed example-robot-data `robots` folder: `$MEMMO_ROBOT_DATA`, then the
    /// Python environments (`$VIRTUAL_ENV`, a `.venv` in the working directory or next to the
    /// executable), then `/opt/openrobots`.
    pub fn find_robots_dir() -> Result<PathBuf> {
        let mut tried = Vec::new();
        let mut candidates: Vec<PathBuf> = Vec::new();
        if let Ok(p) = std::env::var("MEMMO_ROBOT_DATA") {
            candidates.push(PathBuf::from(p));
        }
        let mut prefixes: Vec<PathBuf> = Vec::new();
        if let Ok(p) = std::env::var("VIRTUAL_ENV") {
            prefixes.push(PathBuf::from(p));
        }
        if let Ok(cwd) = std::env::current_dir() {
            for anc in cwd.ancestors() {
                prefixes.push(anc.join(".venv"));
            }
        }
        if let Ok(exe) = std::env::current_exe() {
            for anc in exe.ancestors() {
                prefixes.push(anc.join(".venv"));
                prefixes.push(anc.to_path_buf());
            }
        }
        for prefix in prefixes {
            let lib = prefix.join("lib");
            if let Ok(entries) = std::fs::read_dir(&lib) {
                for e in entries.flatten() {
                    let name = e.file_name();
                    if name.to_string_lossy().starts_with("python") {
                        candidates.push(e.path().join("site-packages/cmeel.prefix/share/example-robot-data/robots"));
                    }
                }
            }
        }
        candidates.push(PathBuf::from("/opt/openrobots/share/example-robot-data/robots"));
        for c in candidates {
            if c.join("talos_data/robots/talos_reduced.urdf").is_file() {
                return Ok(c);
            }
            tried.push(c.display().to_string());
        }
        Err(DynamicsError::MissingRobotData(format!(
            "example-robot-data (talos_data) not found; set MEMMO_ROBOT_DATA to its 'robots' folder or run scripts/setup. Looked in: {}",
            tried.join(", ")
        )))
    }

    /// The installed Talos files.
    pub fn find_talos() -> Result<Self> {
        Ok(Self::talos_in(&Self::find_robots_dir()?))
    }
}

/// Builds a preset from the given (or installed) Talos files.
pub fn load_preset(preset: Preset, files: Option<&RobotFiles>) -> Result<Model> {
    let files = match files {
        Some(f) => f.clone(),
        None => RobotFiles::find_talos()?,
    };
    for p in [&files.urdf, &files.srdf] {
        if !p.is_file() {
            return Err(DynamicsError::MissingRobotData(format!("{} does not exist", p.display())));
        }
    }
    let full = load_model(
        &files.urdf,
        &ModelOptions {
            free_flyer: preset.free_flyer(),
            srdf: Some(files.srdf.clone()),
            free_flyer_bounds: if preset.free_flyer() { Some(1.0) } else { None },
            ..Default::default()
        },
    )?;
    let Some(active) = preset.active_joints() else {
        let mut m = full;
        m.name = preset.name().into();
        return Ok(m);
    };
    let locked: Vec<usize> = (1..full.njoints()).filter(|&j| full.names[j] != "root_joint" && !active.contains(&full.names[j])).collect();
    let q = full.reference_configuration("half_sitting")?.clone();
    let mut m = build_reduced_model(&full, &locked, q.as_slice())?;
    m.name = preset.name().into();
    Ok(m)
}
