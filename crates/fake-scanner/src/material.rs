//! Surface materials and the reflectivity model.
//!
//! A return's strength, as a fraction of full scale before the global `reflectivity.scale`, is
//! - `diffuse` (paper, walls, metal): `albedo · cos θ` (Lambert),
//! - `retro` (reflective tape): `albedo · cos(θ)^exponent` — retro-reflective sheeting sends
//!   most light back along the beam up to large incidence angles, so the exponent is small,
//! - `specular` (shiny walls, polished metal): `albedo · exp(−(θ/lobe)²) + diffuse · cos θ` —
//!   blinding near the normal, dull elsewhere (bait for a detector that only thresholds),
//!
//! times the range term `1 / (1 + (r / range_half)²)`, times `scale · 255`, plus Gaussian noise
//! of `reflectivity.noise` counts, rounded and clamped to 1…255 (0 is reserved for no echo).

use std::collections::BTreeMap;

use serde::Deserialize;

/// How a material sends light back.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaterialKind {
    /// Lambertian: paper, paint, cardboard.
    Diffuse,
    /// Retro-reflective sheeting (the marker tape).
    Retro,
    /// Mirror-like with a narrow lobe around the normal.
    Specular,
}

/// One material's reflectivity parameters (a `[materials.NAME]` table in a scene).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Diffuse, retro or specular.
    pub kind: MaterialKind,
    /// Return at normal incidence and zero range, fraction of full scale.
    pub albedo: f64,
    /// `retro`: exponent of cos θ.
    #[serde(default = "default_exponent")]
    pub exponent: f64,
    /// `specular`: width of the lobe, degrees.
    #[serde(default = "default_lobe")]
    pub lobe_deg: f64,
    /// `specular`: diffuse part beside the lobe, fraction of full scale.
    #[serde(default)]
    pub diffuse: f64,
    /// Whether the tape range bias applies (retro-reflective surfaces read long).
    #[serde(default)]
    pub biased: bool,
}

fn default_exponent() -> f64 {
    0.3
}

fn default_lobe() -> f64 {
    4.0
}

impl MaterialSpec {
    fn new(kind: MaterialKind, albedo: f64) -> MaterialSpec {
        MaterialSpec {
            kind,
            albedo,
            exponent: default_exponent(),
            lobe_deg: default_lobe(),
            diffuse: 0.0,
            biased: kind == MaterialKind::Retro,
        }
    }

    /// Checks the numbers; the message says which one is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=2.0).contains(&self.albedo) {
            return Err(format!("albedo must be in 0..=2, found {}", self.albedo));
        }
        if !(0.0..=10.0).contains(&self.exponent) {
            return Err(format!(
                "exponent must be in 0..=10, found {}",
                self.exponent
            ));
        }
        if !(self.lobe_deg > 0.0 && self.lobe_deg <= 90.0) {
            return Err(format!(
                "lobe_deg must be in (0, 90], found {}",
                self.lobe_deg
            ));
        }
        if !(0.0..=2.0).contains(&self.diffuse) {
            return Err(format!("diffuse must be in 0..=2, found {}", self.diffuse));
        }
        Ok(())
    }

    /// Return strength at incidence `theta` (radians from the normal), before range and scale.
    pub fn response(&self, theta: f64) -> f64 {
        let c = theta.cos().max(0.0);
        match self.kind {
            MaterialKind::Diffuse => self.albedo * c,
            MaterialKind::Retro => self.albedo * c.powf(self.exponent),
            MaterialKind::Specular => {
                let x = theta / self.lobe_deg.to_radians();
                self.albedo * (-x * x).exp() + self.diffuse * c
            }
        }
    }
}

/// The materials known to a scene: the built-in ones, overridden or extended by the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Materials {
    by_name: BTreeMap<String, MaterialSpec>,
}

/// Material of reflective sub-faces (code bit 1).
pub const TAPE: &str = "tape";
/// Material of non-reflective sub-faces (code bit 0).
pub const PAPER: &str = "paper";
/// Material of a marker solid's plain sides.
pub const LEG: &str = "metal";

impl Default for Materials {
    fn default() -> Self {
        use MaterialKind::*;
        let mut by_name = BTreeMap::new();
        by_name.insert(TAPE.to_owned(), MaterialSpec::new(Retro, 0.9));
        by_name.insert(PAPER.to_owned(), MaterialSpec::new(Diffuse, 0.3));
        by_name.insert("wall".to_owned(), MaterialSpec::new(Diffuse, 0.2));
        by_name.insert(LEG.to_owned(), MaterialSpec::new(Diffuse, 0.12));
        by_name.insert("black".to_owned(), MaterialSpec::new(Diffuse, 0.03));
        let mut shiny = MaterialSpec::new(Specular, 0.95);
        shiny.diffuse = 0.1;
        by_name.insert("shiny".to_owned(), shiny);
        Materials { by_name }
    }
}

impl Materials {
    /// Adds or replaces a material.
    pub fn insert(&mut self, name: String, spec: MaterialSpec) {
        self.by_name.insert(name, spec);
    }

    /// The material called `name`.
    pub fn get(&self, name: &str) -> Option<&MaterialSpec> {
        self.by_name.get(name)
    }

    /// Index of a material (stable: names are sorted).
    pub fn index(&self, name: &str) -> Option<usize> {
        self.by_name.keys().position(|k| k == name)
    }

    /// All materials in index order.
    pub fn specs(&self) -> Vec<&MaterialSpec> {
        self.by_name.values().collect()
    }

    /// The names, comma-separated, for error messages.
    pub fn names(&self) -> String {
        self.by_name.keys().cloned().collect::<Vec<_>>().join(", ")
    }
}
