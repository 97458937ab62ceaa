//! Fluid property tables at 1 atm, generated from CoolProp by `cargo xtask coolprop-tables`
//! (committed under `core/tables/`, listed in `tables_list.rs`; a test regenerates them to catch
//! stale ones). A scene's material can write `fluid = "Water"` with a `temperature` to take its
//! constants from the table, and fields can read temperature-dependent properties from it.
//!
//! Why tables and not CoolProp at run time: its Rust wrapper (rfluids) bundles a library that
//! needs glibc 2.38 and does not load on our Debian 12 machines, and a table lookup is what a
//! time step can afford anyway.

use std::sync::OnceLock;

include!("tables_list.rs");

/// Properties at one temperature (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Properties {
    /// kg/m^3.
    pub density: f64,
    /// Pa s.
    pub viscosity: f64,
    /// W/(m K).
    pub conductivity: f64,
    /// J/(kg K).
    pub heat_capacity: f64,
    /// 1/K.
    pub thermal_expansion: f64,
}

impl Properties {
    /// The properties by their material key names.
    pub fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("density", self.density),
            ("viscosity", self.viscosity),
            ("conductivity", self.conductivity),
            ("heat_capacity", self.heat_capacity),
            ("thermal_expansion", self.thermal_expansion),
        ]
    }
}

/// One fluid's table: properties against temperature, interpolated linearly.
#[derive(Debug, Clone, PartialEq)]
pub struct PropertyTable {
    /// CoolProp's fluid name.
    pub fluid: String,
    /// Temperatures in K, ascending.
    pub temperature: Vec<f64>,
    rows: Vec<Properties>,
}

impl PropertyTable {
    /// Parses the CSV written by the generator (`#` comment lines, a header, then rows).
    pub fn parse(fluid: &str, text: &str) -> Result<Self, String> {
        let mut temperature = Vec::new();
        let mut rows = Vec::new();
        for (k, line) in text.lines().enumerate().filter(|(_, l)| !l.starts_with('#')).skip(1) {
            let v: Vec<f64> = line
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| format!("{fluid} table, line {}: {e}", k + 1))?;
            if v.len() != 6 {
                return Err(format!("{fluid} table, line {}: {} columns instead of 6", k + 1, v.len()));
            }
            if temperature.last().is_some_and(|&t| t >= v[0]) {
                return Err(format!("{fluid} table, line {}: temperatures must ascend", k + 1));
            }
            temperature.push(v[0]);
            rows.push(Properties {
                density: v[1],
                viscosity: v[2],
                conductivity: v[3],
                heat_capacity: v[4],
                thermal_expansion: v[5],
            });
        }
        if rows.len() < 2 {
            return Err(format!("{fluid} table: fewer than two rows"));
        }
        Ok(Self { fluid: fluid.to_string(), temperature, rows })
    }

    /// Temperature range in K.
    pub fn range(&self) -> (f64, f64) {
        (self.temperature[0], *self.temperature.last().expect("two rows"))
    }

    /// The properties at `t` (K), or why not (outside the table).
    pub fn at(&self, t: f64) -> Result<Properties, String> {
        let (lo, hi) = self.range();
        if !(t >= lo && t <= hi) {
            return Err(format!("T = {t} K is outside the {} table ({lo}-{hi} K at 1 atm)", self.fluid));
        }
        let k = self.temperature.partition_point(|&x| x <= t).clamp(1, self.temperature.len() - 1);
        let (t0, t1) = (self.temperature[k - 1], self.temperature[k]);
        let w = (t - t0) / (t1 - t0);
        let (a, b) = (&self.rows[k - 1], &self.rows[k]);
        let mix = |x: f64, y: f64| x + w * (y - x);
        Ok(Properties {
            density: mix(a.density, b.density),
            viscosity: mix(a.viscosity, b.viscosity),
            conductivity: mix(a.conductivity, b.conductivity),
            heat_capacity: mix(a.heat_capacity, b.heat_capacity),
            thermal_expansion: mix(a.thermal_expansion, b.thermal_expansion),
        })
    }
}

fn all() -> &'static [PropertyTable] {
    static TABLES: OnceLock<Vec<PropertyTable>> = OnceLock::new();
    TABLES.get_or_init(|| {
        COOLPROP_TABLES
            .iter()
            .map(|(name, text)| PropertyTable::parse(name, text).expect("the committed tables parse (tested)"))
            .collect()
    })
}

/// The table of `fluid` (CoolProp's name, any case).
pub fn table(fluid: &str) -> Option<&'static PropertyTable> {
    all().iter().find(|t| t.fluid.eq_ignore_ascii_case(fluid))
}

/// The fluids with a table.
pub fn fluids() -> Vec<&'static str> {
    all().iter().map(|t| t.fluid.as_str()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_committed_table_parses_and_interpolates_between_its_rows() {
        assert!(fluids().contains(&"Water") && fluids().contains(&"Air"));
        let w = table("water").unwrap();
        let (a, b) = (w.at(293.0).unwrap(), w.at(294.0).unwrap());
        let m = w.at(293.5).unwrap();
        assert!((m.density - 0.5 * (a.density + b.density)).abs() < 1e-12);
        // Water at 20 C (IAPWS): 998.2 kg/m^3, 1.002e-3 Pa s.
        let p = w.at(293.15).unwrap();
        assert!((p.density - 998.2).abs() < 0.1, "{p:?}");
        assert!((p.viscosity - 1.002e-3).abs() < 5e-6, "{p:?}");
        assert!(w.at(400.0).unwrap_err().contains("outside the Water table"));
        assert!(w.at(f64::NAN).is_err());
    }
}
