//! Martin and Moyce's dam-break front (1952, n^2 = 2, a = 2.25 in) as (T, Z) points, from
//! tests/data/01b_martin_moyce_n2_2_a2.25in.csv: a copy of
//! ../shared/reference/01b_martin_moyce_n2_2_a2.25in.csv, since a fresh clone has no ../shared.
//! One reader for the band tests (tests/fluid.rs) and `cargo xtask validate fluid` / `study`
//! (xtask/src/fluid.rs includes this file).

use std::path::Path;

/// All (T, Z) points of the copy, `root` being the workspace's root; a line that is not two
/// numbers (other than a `#` comment or the `T,Z` header) is an error naming it.
pub fn martin_moyce(root: &Path) -> Result<Vec<(f64, f64)>, String> {
    let path = root.join("tests/data/01b_martin_moyce_n2_2_a2.25in.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#') && !l.starts_with('T'))
        .map(|(i, l)| {
            let number = |x: &str| x.trim().parse::<f64>().ok();
            match l.split_once(',').map(|(t, z)| (number(t), number(z))) {
                Some((Some(t), Some(z))) => Ok((t, z)),
                _ => Err(format!("{}:{}: not a T,Z pair of numbers: {l:?}", path.display(), i + 1)),
            }
        })
        .collect()
}
