//! Parameter sweeps: one base scene, a list of keys with the values each takes, expanded into the
//! Cartesian product of independent runs. Each run is written as a scene file of its own, so it
//! can be rerun by hand, run locally by `ciliasim sweep`, or as one task of a Slurm job array.
//!
//! This module only expands, checks and writes files; running the scenes is the command line's.
//!
//! A sweep file:
//! ```toml
//! scene = "deposition.toml"          # the base scene, relative to the sweep file
//! out_dir = "deposition_sweep"       # where run_NNN.toml, .h5, manifest.tsv and the job script go
//! [[parameter]]
//! key = "actuation.sperm_number"     # dotted path into the scene; array entries by index
//! values = [3.0, 4.0, 5.0]
//! [[parameter]]
//! key = "particle.0.center"
//! values = [[30.0, 30.0, 30.0], [30.0, 40.0, 30.0]]
//! ```

use crate::scene::{Plan, SceneError, SceneSource};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A sweep file as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// The base scene, relative to the sweep file.
    pub scene: PathBuf,
    /// Output folder, relative to the sweep file (default: `<sweep file stem>_runs`).
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
    #[serde(rename = "parameter")]
    pub parameters: Vec<Parameter>,
}

/// One swept key and its values.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    pub key: String,
    pub values: Vec<toml::Value>,
}

/// One expanded run.
#[derive(Clone, Debug)]
pub struct SweepRun {
    pub index: usize,
    /// The run's scene file.
    pub scene_file: PathBuf,
    /// The run's scene text (the base scene with the swept values and the output file set).
    pub text: String,
    /// (key, value as TOML) of every swept parameter.
    pub values: Vec<(String, String)>,
}

/// Errors of a sweep.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file or its base scene cannot be read.
    #[error("cannot read {file}: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    /// The sweep file is malformed.
    #[error("sweep file {file}: {message}")]
    Parse { file: String, message: String },
    /// A swept key does not name a value of the base scene.
    #[error("sweep file {file}: parameter key `{key}`: {reason}")]
    BadKey {
        file: String,
        key: String,
        reason: String,
    },
    /// An expanded run is not a valid scene.
    #[error("sweep run {index} ({values}): {source}")]
    InvalidRun {
        index: usize,
        values: String,
        source: Box<SceneError>,
    },
    /// The output folder or a run file cannot be written.
    #[error("cannot write {file}: {source}")]
    Write {
        file: String,
        source: std::io::Error,
    },
}

/// A sweep expanded into runs, ready to be written.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub out_dir: PathBuf,
    pub runs: Vec<SweepRun>,
    pub keys: Vec<String>,
}

fn set_path(root: &mut toml::Value, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().ok_or("empty key")?;
    let mut node = root;
    for p in parts {
        node = match node {
            toml::Value::Table(t) => t
                .get_mut(p)
                .ok_or_else(|| format!("the base scene has no `{p}`"))?,
            toml::Value::Array(a) => {
                let i: usize = p
                    .parse()
                    .map_err(|_| format!("`{p}` should be an array index"))?;
                let n = a.len();
                a.get_mut(i)
                    .ok_or_else(|| format!("index {i} is past the {n} entries"))?
            }
            _ => return Err(format!("`{p}` is inside a value, not a table")),
        };
    }
    match node {
        toml::Value::Table(t) => {
            // New keys are allowed (a default the base scene left out); scene validation then
            // refuses the ones that do not exist.
            t.insert(last.to_string(), value);
            Ok(())
        }
        toml::Value::Array(a) => {
            let i: usize = last
                .parse()
                .map_err(|_| format!("`{last}` should be an array index"))?;
            let n = a.len();
            let slot = a
                .get_mut(i)
                .ok_or_else(|| format!("index {i} is past the {n} entries"))?;
            *slot = value;
            Ok(())
        }
        _ => Err("the key runs past a plain value".into()),
    }
}

impl Sweep {
    /// Reads a sweep file and its base scene, expands the Cartesian product of the parameters and
    /// checks every run as a scene.
    pub fn read(path: &Path) -> Result<Self, SweepError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SweepError::Read {
            file: file.clone(),
            source,
        })?;
        let cfg: SweepConfig = toml::from_str(&text).map_err(|e| SweepError::Parse {
            file: file.clone(),
            message: e.to_string(),
        })?;
        let base_dir = path.parent().unwrap_or(Path::new("."));
        let scene_path = base_dir.join(&cfg.scene);
        let scene_text =
            std::fs::read_to_string(&scene_path).map_err(|source| SweepError::Read {
                file: scene_path.display().to_string(),
                source,
            })?;
        let base: toml::Value = toml::from_str(&scene_text).map_err(|e| SweepError::Parse {
            file: scene_path.display().to_string(),
            message: e.to_string(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "sweep".into());
        let out_dir = base_dir.join(
            cfg.out_dir
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("{stem}_runs"))),
        );
        if cfg.parameters.is_empty() {
            return Err(SweepError::Parse {
                file,
                message: "a sweep needs at least one [[parameter]]".into(),
            });
        }
        for p in &cfg.parameters {
            if p.values.is_empty() {
                return Err(SweepError::BadKey {
                    file,
                    key: p.key.clone(),
                    reason: "has no values".into(),
                });
            }
        }
        let total: usize = cfg.parameters.iter().map(|p| p.values.len()).product();
        let mut runs = Vec::with_capacity(total);
        for index in 0..total {
            let mut doc = base.clone();
            let mut rest = index;
            let mut values = Vec::new();
            // The last parameter varies fastest.
            let mut choice = vec![0; cfg.parameters.len()];
            for (k, p) in cfg.parameters.iter().enumerate().rev() {
                choice[k] = rest % p.values.len();
                rest /= p.values.len();
            }
            for (p, &c) in cfg.parameters.iter().zip(&choice) {
                let v = p.values[c].clone();
                values.push((p.key.clone(), v.to_string()));
                set_path(&mut doc, &p.key, v).map_err(|reason| SweepError::BadKey {
                    file: file.clone(),
                    key: p.key.clone(),
                    reason,
                })?;
            }
            let name = format!("run_{index:03}");
            let results = format!("{name}.h5");
            if let toml::Value::Table(t) = &mut doc {
                t.insert("name".into(), toml::Value::String(name.clone()));
                let out = t
                    .entry("output")
                    .or_insert_with(|| toml::Value::Table(Default::default()));
                if let toml::Value::Table(o) = out {
                    o.insert("file".into(), toml::Value::String(results));
                }
            }
            let text = toml::to_string(&doc).map_err(|e| SweepError::Parse {
                file: file.clone(),
                message: e.to_string(),
            })?;
            let scene_file = out_dir.join(format!("{name}.toml"));
            let listed = values
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ");
            let src =
                SceneSource::parse(&text, &scene_file.display().to_string()).map_err(|source| {
                    SweepError::InvalidRun {
                        index,
                        values: listed.clone(),
                        source: Box::new(source),
                    }
                })?;
            Plan::from_scene(&src).map_err(|source| SweepError::InvalidRun {
                index,
                values: listed,
                source: Box::new(source),
            })?;
            runs.push(SweepRun {
                index,
                scene_file,
                text,
                values,
            });
        }
        Ok(Sweep {
            out_dir,
            runs,
            keys: cfg.parameters.iter().map(|p| p.key.clone()).collect(),
        })
    }

    /// Writes every run's scene, a manifest (run, then one column per key) and a Slurm array job.
    pub fn write(&self, binary: &str) -> Result<(), SweepError> {
        let write = |path: &Path, text: &str| {
            std::fs::write(path, text).map_err(|source| SweepError::Write {
                file: path.display().to_string(),
                source,
            })
        };
        std::fs::create_dir_all(&self.out_dir).map_err(|source| SweepError::Write {
            file: self.out_dir.display().to_string(),
            source,
        })?;
        let mut manifest = format!("run\t{}\n", self.keys.join("\t"));
        for r in &self.runs {
            write(&r.scene_file, &r.text)?;
            let vals: Vec<&str> = r.values.iter().map(|(_, v)| v.as_str()).collect();
            manifest.push_str(&format!("run_{:03}\t{}\n", r.index, vals.join("\t")));
        }
        write(&self.out_dir.join("manifest.tsv"), &manifest)?;
        write(&self.out_dir.join("job.sbatch"), &self.slurm_script(binary))?;
        Ok(())
    }

    /// A Slurm array job with one task per run; submit it from the output folder with `sbatch job.sbatch`.
    pub fn slurm_script(&self, binary: &str) -> String {
        format!(
            "#!/bin/bash\n\
             #SBATCH --job-name=ciliasim-sweep\n\
             #SBATCH --array=0-{last}\n\
             #SBATCH --output=run_%3a.log\n\
             # One independent ciliasim run per array task; run it from this folder.\n\
             set -euo pipefail\n\
             run=$(printf 'run_%03d' \"$SLURM_ARRAY_TASK_ID\")\n\
             exec {binary} run \"$run.toml\" --quiet\n",
            last = self.runs.len() - 1
        )
    }
}
