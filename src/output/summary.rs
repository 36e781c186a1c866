//! Reading back what a finished (or unfinished) run recorded about itself: its status, the steps
//! it completed, the scene it ran and its measurement summary. The sweep uses it to skip cases
//! whose results are complete and to collect every case's measurements into one table.

use std::path::Path;

use super::OutputError;

/// What a results file says about its run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunRecord {
    /// "running" while the run writes, then "completed", "interrupted at step ..." or "failed: ...".
    pub status: String,
    /// Steps completed at the end (`None` while the run has not finished).
    pub steps_completed: Option<u64>,
    pub wall_seconds: Option<f64>,
    /// The scene text the run was started with.
    pub scene_text: String,
    /// The numeric attributes of /measurements (name and values), sorted by name; empty when
    /// the run measured nothing.
    pub measurements: Vec<(String, Vec<f64>)>,
}

impl RunRecord {
    /// Whether the run completed all `steps` of the scene `scene_text`.
    pub fn is_complete(&self, scene_text: &str, steps: u64) -> bool {
        self.status == "completed"
            && self.steps_completed == Some(steps)
            && self.scene_text == scene_text
    }
}

/// Most numeric values of one measurement attribute taken into a summary: the summary attributes
/// are scalars and 3-vectors; anything longer is not a summary value.
#[cfg(feature = "hdf5")]
const MAX_SUMMARY_VALUES: usize = 16;

/// Reads the run record of the results file `path`.
#[cfg(feature = "hdf5")]
pub fn read_run_record(path: &Path) -> Result<RunRecord, OutputError> {
    use hdf5::types::VarLenUnicode;
    let file = hdf5::File::open(path).map_err(|source| OutputError::Open {
        path: path.to_path_buf(),
        action: "open",
        source,
    })?;
    let string = |name: &str| -> Option<String> {
        file.attr(name)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .ok()
            .map(|s| s.as_str().to_string())
    };
    let status = string("status").unwrap_or_else(|| "unknown (no status attribute)".into());
    let scene_text = string("scene_text").unwrap_or_default();
    let steps_completed = file
        .attr("steps_completed")
        .and_then(|a| a.read_scalar::<u64>())
        .ok();
    let wall_seconds = file
        .attr("wall_seconds")
        .and_then(|a| a.read_scalar::<f64>())
        .ok();
    let mut measurements = Vec::new();
    if let Ok(group) = file.group("measurements") {
        let mut names = group.attr_names().unwrap_or_default();
        names.sort();
        for name in names {
            let Ok(attr) = group.attr(&name) else {
                continue;
            };
            if attr.size() > MAX_SUMMARY_VALUES {
                continue;
            }
            if let Ok(v) = attr.read_raw::<f64>() {
                measurements.push((name, v));
            }
        }
    }
    Ok(RunRecord {
        status,
        steps_completed,
        wall_seconds,
        scene_text,
        measurements,
    })
}

/// Always fails: this build has no HDF5 support.
#[cfg(not(feature = "hdf5"))]
pub fn read_run_record(path: &Path) -> Result<RunRecord, OutputError> {
    Err(OutputError::Disabled {
        path: path.to_path_buf(),
    })
}
