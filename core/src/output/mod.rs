//! Output files: VTU frames with a PVD index for ParaView, `probes.csv`, `summary.json` and
//! checkpoints. Every file is written atomically (to a temporary name, then renamed), so a
//! crash or an interrupt never leaves a half-written file.

pub mod checkpoint;
pub mod summary;
pub mod vtu;

use std::path::Path;

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)?;
        }
    }
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// The probes table: header `time,<names>` and one row per output time.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeTable {
    /// Column names after `time`.
    pub names: Vec<String>,
    /// Rows: time then one value per name.
    pub rows: Vec<Vec<f64>>,
}

impl ProbeTable {
    /// The CSV text.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(32 * (self.rows.len() + 1) * (self.names.len() + 1));
        s.push_str("time");
        for n in &self.names {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for r in &self.rows {
            for (k, v) in r.iter().enumerate() {
                if k > 0 {
                    s.push(',');
                }
                s.push_str(&format!("{v:e}"));
            }
            s.push('\n');
        }
        s
    }
}
