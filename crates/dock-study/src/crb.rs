//! The Cramér-Rao bound of the station pose for one scan's geometry.
//!
//! Measurement model (the fake scanner's, and the microScan3 data sheet's): beam `i` leaves the
//! scanner at a known angle along the unit vector `u_i` and reports the range
//! `r̃_i = r_i(ξ) + ε_i`, `ε_i ~ N(0, σ_r(r_i)²)`, `σ_r(r) = σ0 + σ1·r`, then rounded to
//! `q` = 1 mm (which adds `q²/12` to the variance). `ξ = (x, y, yaw)` is the station frame in
//! base_link.
//!
//! A beam that hits model face `f` (normal `n_f` and point `a_f` in station coordinates) ends
//! where the signed distance `d(p, ξ) = n_fᵀ (R(yaw)ᵀ (p − t) − a_f)` of `p = s + r·u_i`
//! vanishes. By the implicit function theorem
//! `∂r_i/∂ξ = −(∂d/∂ξ) / (∂d/∂r)` with `∂d/∂r = (R n_f)ᵀ u_i = ±cos(incidence_i)`.
//! The Fisher information of independent Gaussian ranges is
//!
//! ```text
//! I(ξ) = Σ_i (∂r_i/∂ξ)(∂r_i/∂ξ)ᵀ / σ_i²  =  Σ_i J_i J_iᵀ / σ_n,i²,
//! J_i = ∂d/∂ξ = ( −(R n_f)ₓ, −(R n_f)ᵧ, n_fᵀ (dRᵀ/dyaw) (p_i − t) ),
//! σ_n,i = sqrt(σ_r(r_i)² + q²/12) · |cos(incidence_i)|,
//! ```
//!
//! i.e. the range noise projected on the face normal. The bound is `I⁻¹`: no unbiased
//! estimator of ξ from these beams has a smaller covariance. The detector weights each point
//! by `1/(σ_r·max(|cos|, 0.25))²`, the same projection floored at 75.5° (where footprint and
//! tape bias dominate), so it can reach the bound except at grazing incidence; the study's
//! σ/√CRB ratio shows how close it gets.

use dock_detect::{Pose, StationModel};
use fake_scanner::scene::Scene;
use fake_scanner::world::World;
use nalgebra::{Matrix3, Point2, Vector2, Vector3};

/// The fake scanner's range quantum (m): ranges are reported in whole millimetres.
pub const RANGE_QUANTUM_M: f64 = 0.001;

/// Smallest |cos(incidence)| used: a beam exactly along a face carries no information but would
/// divide by zero (the fake scanner drops echoes beyond 87° anyway).
pub const MIN_COS_INCIDENCE: f64 = 1e-6;

/// The range noise model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeNoise {
    /// σ at zero range (m).
    pub sigma0: f64,
    /// σ growth per metre (m/m).
    pub sigma1: f64,
    /// Reporting quantum (m); adds quantum²/12 to the variance.
    pub quantum: f64,
}

impl RangeNoise {
    /// The noise of a scene (quantized to [`RANGE_QUANTUM_M`]).
    pub fn of(scene: &Scene) -> RangeNoise {
        RangeNoise {
            sigma0: scene.noise.sigma0,
            sigma1: scene.noise.sigma1,
            quantum: RANGE_QUANTUM_M,
        }
    }

    /// σ of a reported range at `r` (m), quantization included.
    pub fn sigma_range(&self, r: f64) -> f64 {
        let s = self.sigma0 + self.sigma1 * r.max(0.0);
        (s * s + self.quantum * self.quantum / 12.0).sqrt()
    }

    /// σ of the point-to-face distance of a beam at range `r` hitting at `incidence` (rad).
    pub fn sigma_normal(&self, r: f64, incidence: f64) -> f64 {
        self.sigma_range(r) * incidence.cos().abs().max(MIN_COS_INCIDENCE)
    }
}

/// One noise-free beam that ends on a coded face of a station.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaceBeam {
    /// Station index (scene order = model order).
    pub station: usize,
    /// Marker index in the station.
    pub marker: usize,
    /// Face index in the marker.
    pub face: usize,
    /// True range (m).
    pub range: f64,
    /// Angle between the beam and the face normal (rad).
    pub incidence: f64,
    /// Where the beam ends, base_link.
    pub point: Point2<f64>,
}

/// Ray-casts every beam of scanner `scanner` of `scene` with the vehicle at `vehicle` (world)
/// and keeps the beams that end on a coded station face and would give an echo.
pub fn face_beams(scene: &Scene, world: &World, scanner: usize, vehicle: &Pose) -> Vec<FaceBeam> {
    let Some(sc) = scene.scanners.get(scanner) else {
        return Vec::new();
    };
    let dev = &sc.device;
    let scanner_pose = vehicle * sc.mount.pose;
    let origin = Point2::from(scanner_pose.translation.vector);
    let heading = scanner_pose.rotation.angle();
    let mirror = if sc.mount.upside_down { -1.0 } else { 1.0 };
    let to_base = vehicle.inverse();
    let refl = &scene.reflectivity;
    let mut out = Vec::new();
    for i in 0..usize::from(dev.beams) {
        let a = heading + mirror * dev.beam_angle(i);
        let dir = Vector2::new(a.cos(), a.sin());
        let Some(hit) = world.cast(origin, dir, dev.range_max) else {
            continue;
        };
        let panel = &world.panels[hit.panel];
        let Some(tag) = panel.tag else {
            continue;
        };
        // The same echo conditions as the fake scanner's ray tracer.
        if hit.incidence > refl.max_incidence {
            continue;
        }
        let falloff = 1.0 / (1.0 + (hit.range / refl.range_half).powi(2));
        let strength =
            world.materials[panel.material].response(hit.incidence) * falloff * refl.scale;
        if strength < refl.min_echo {
            continue;
        }
        out.push(FaceBeam {
            station: tag.station,
            marker: tag.marker,
            face: tag.face,
            range: hit.range,
            incidence: hit.incidence,
            point: to_base * (origin + dir * hit.range),
        });
    }
    out
}

/// Fisher information of the station pose `station_in_base` = (x, y, yaw) from `beams` on the
/// faces `faces` ((marker, face) index pairs) of station `station` (model `model`).
pub fn fisher(
    model: &StationModel,
    station: usize,
    station_in_base: &Pose,
    beams: &[FaceBeam],
    faces: &[(usize, usize)],
    noise: &RangeNoise,
) -> Matrix3<f64> {
    let t = station_in_base.translation.vector;
    let (s, c) = station_in_base.rotation.angle().sin_cos();
    let mut info = Matrix3::zeros();
    for b in beams
        .iter()
        .filter(|b| b.station == station && faces.contains(&(b.marker, b.face)))
    {
        let Some(f) = model
            .markers
            .get(b.marker)
            .and_then(|m| m.faces.get(b.face))
        else {
            continue;
        };
        let d = f.to - f.from;
        let len = d.norm();
        if len <= 0.0 {
            continue;
        }
        let n = Vector2::new(-d.y, d.x) / len;
        let v = b.point.coords - t;
        let rn = Vector2::new(c * n.x - s * n.y, s * n.x + c * n.y);
        // d(Rᵀ v)/d yaw = [[−s, c], [−c, −s]] v.
        let dq = Vector2::new(-s * v.x + c * v.y, -c * v.x - s * v.y);
        let j = Vector3::new(-rn.x, -rn.y, n.dot(&dq));
        let sn = noise.sigma_normal(b.range, b.incidence);
        info += j * j.transpose() / (sn * sn);
    }
    info
}

/// The bound `I⁻¹`, `None` when the information leaves a direction free (fewer than two
/// non-parallel faces).
pub fn bound(info: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let d = Vector3::new(info[(0, 0)], info[(1, 1)], info[(2, 2)]);
    if d.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return None;
    }
    // Scale-free conditioning test, as the detector's own degeneracy test.
    let scale = Matrix3::from_diagonal(&d.map(|v| 1.0 / v.sqrt()));
    let corr = scale * info * scale;
    if corr.symmetric_eigenvalues().min() <= dock_detect::fit::DEGENERATE_EPS {
        return None;
    }
    info.try_inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dock_detect::geometry::pose;
    use dock_detect::{FaceModel, MarkerModel};

    fn l_station() -> StationModel {
        StationModel {
            name: "S".into(),
            dock: Pose::identity(),
            filter_window: 5,
            markers: vec![MarkerModel {
                name: "m".into(),
                centre: Point2::new(0.1, 0.1),
                faces: vec![
                    FaceModel {
                        code: 7,
                        from: Point2::new(0.0, 0.0),
                        to: Point2::new(0.2, 0.0),
                    },
                    FaceModel {
                        code: 5,
                        from: Point2::new(0.2, 0.0),
                        to: Point2::new(0.2, 0.2),
                    },
                ],
            }],
        }
    }

    const NOISE: RangeNoise = RangeNoise {
        sigma0: 0.002,
        sigma1: 0.0,
        quantum: 0.0,
    };

    /// Points along one face head-on: the offset along the normal has variance σ²/N and the
    /// yaw σ²/Σ(u−ū)², the textbook line-fit results.
    #[test]
    fn one_face_head_on_gives_the_line_fit_variances() {
        let s = l_station();
        let station = pose(0.0, 0.0, 0.0);
        let us: Vec<f64> = (0..21).map(|i| i as f64 * 0.01).collect();
        let beams: Vec<FaceBeam> = us
            .iter()
            .map(|&u| FaceBeam {
                station: 0,
                marker: 0,
                face: 0,
                range: 1.0,
                incidence: 0.0,
                point: Point2::new(u, 0.0),
            })
            .collect();
        let info = fisher(&s, 0, &station, &beams, &[(0, 0)], &NOISE);
        // x is free with one face: no bound.
        assert!(bound(&info).is_none());
        let n = us.len() as f64;
        let mean = us.iter().sum::<f64>() / n;
        let suu: f64 = us.iter().map(|u| (u - mean) * (u - mean)).sum();
        // The (y, yaw) block, inverted, about the centroid.
        let iyy = info[(1, 1)];
        assert!((iyy - n / 4e-6).abs() / iyy < 1e-12);
        let det = info[(1, 1)] * info[(2, 2)] - info[(1, 2)] * info[(2, 1)];
        let var_yaw = info[(1, 1)] / det;
        assert!((var_yaw - 4e-6 / suu).abs() / var_yaw < 1e-9, "{var_yaw}");
    }

    /// Oblique beams carry more information per point: σ_n = σ_r·cos(incidence).
    #[test]
    fn incidence_shrinks_the_normal_sigma() {
        let n = RangeNoise {
            sigma0: 0.0025,
            sigma1: 0.0005,
            quantum: 0.001,
        };
        let s0 = n.sigma_normal(2.0, 0.0);
        let s60 = n.sigma_normal(2.0, 60f64.to_radians());
        assert!((s60 / s0 - 0.5).abs() < 1e-12);
        let expected = (0.0035f64.powi(2) + 1e-6 / 12.0).sqrt();
        assert!((s0 - expected).abs() < 1e-15);
    }

    /// An L gives a bound, and the bound does not depend on where the station stands once the
    /// beams move with it (invariance of the information under a rigid motion of everything).
    #[test]
    fn l_gives_a_bound_that_moves_with_the_station() {
        let s = l_station();
        let mk = |station: &Pose| -> Vec<FaceBeam> {
            let mut v = Vec::new();
            for i in 0..20 {
                let u = 0.005 + i as f64 * 0.01;
                v.push(FaceBeam {
                    station: 0,
                    marker: 0,
                    face: 0,
                    range: 1.0,
                    incidence: 0.3,
                    point: station * Point2::new(u, 0.0),
                });
                v.push(FaceBeam {
                    station: 0,
                    marker: 0,
                    face: 1,
                    range: 1.0,
                    incidence: 1.0,
                    point: station * Point2::new(0.2, u),
                });
            }
            v
        };
        let a = pose(0.0, 0.0, 0.0);
        let b = pose(1.0, -2.0, 0.0);
        let ba = bound(&fisher(&s, 0, &a, &mk(&a), &[(0, 0), (0, 1)], &NOISE)).unwrap();
        let bb = bound(&fisher(&s, 0, &b, &mk(&b), &[(0, 0), (0, 1)], &NOISE)).unwrap();
        // Same yaw: a pure translation leaves the covariance of (x, y, yaw) unchanged.
        assert!((ba - bb).norm() / ba.norm() < 1e-9);
        // And the bound is positive definite.
        assert!(ba.symmetric_eigenvalues().min() > 0.0);
        // Faces not asked for contribute nothing.
        assert_eq!(fisher(&s, 0, &a, &mk(&a), &[], &NOISE), Matrix3::zeros());
        let one = fisher(&s, 0, &a, &mk(&a), &[(0, 1)], &NOISE);
        assert!(bound(&one).is_none());
    }
}
