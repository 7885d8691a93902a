//! From a data-output instance to the detector's scan: the beams, their angles and timing, the
//! errors that refuse a scan, and which configured scanner a datagram belongs to.

use std::net::SocketAddr;

use dock_config::ScannerConfig;
use dock_detect::{Beam, ModelError, Scan, SweepTiming};
use sick_proto::Instance;
use sick_proto::angle::{UNITS_PER_DEGREE, sick_to_rad};

/// Why a pipeline could not be built or a scan not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    /// The detector refuses the configuration's station models or parameters.
    #[error("the detector refuses the configuration: {0}")]
    Model(#[from] ModelError),
    /// `on_instance` was called with a scanner index the configuration does not have.
    #[error("scanner index {index} is not configured (there are {count} scanners)")]
    UnknownScanner {
        /// The index given.
        index: usize,
        /// Number of configured scanners.
        count: usize,
    },
    /// The instance carries no derived-values block, so beam angles are unknown.
    #[error(
        "scanner {scanner}: scan {scan_number} has no derived-values block; enable \"derived \
         values\" in the scanner's data output (CoLa2 feature bit 1)"
    )]
    NoDerivedValues {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
    },
    /// The instance carries no measurement-data block, so there are no beams.
    #[error(
        "scanner {scanner}: scan {scan_number} has no measurement-data block; enable \
         \"measurement data\" in the scanner's data output (CoLa2 feature bit 2)"
    )]
    NoMeasurement {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
    },
    /// The derived values and the measurement block disagree on the number of beams.
    #[error(
        "scanner {scanner}: scan {scan_number}: the derived values announce {derived} beams but \
         the measurement block holds {measured}"
    )]
    BeamCountMismatch {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
        /// `num_beams` of the derived values.
        derived: u16,
        /// Beams in the measurement block.
        measured: usize,
    },
    /// A derived value that makes the beams meaningless.
    #[error("scanner {scanner}: scan {scan_number}: derived value {field} = {value} {why}")]
    BadDerivedValue {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
        /// Which field.
        field: &'static str,
        /// Its value.
        value: i64,
        /// What it must be.
        why: &'static str,
    },
}

/// See [`super::Pipeline::scanner_for`]; usable on a configuration alone.
pub fn scanner_for<'a>(
    scanners: impl IntoIterator<Item = &'a ScannerConfig>,
    dst_port: u16,
    src: SocketAddr,
) -> Option<usize> {
    let mut fallback = None;
    for (i, s) in scanners.into_iter().enumerate() {
        if s.listen.port() != dst_port {
            continue;
        }
        match s.source {
            Some(want) if want.matches(src) => return Some(i),
            Some(_) => {}
            None => {
                fallback.get_or_insert(i);
            }
        }
    }
    fallback
}

/// [`to_scan`] plus when its beams were taken: the derived values' interbeam period, and the
/// reference instant at the last beam.
pub fn to_scan_timed(
    scanner: &str,
    instance: &Instance<'_>,
) -> Result<(Scan, SweepTiming), PipelineError> {
    let mut scan = Scan {
        start_angle: 0.0,
        resolution: 0.0,
        beams: Vec::new(),
    };
    let timing = to_scan_timed_into(scanner, instance, &mut scan)?;
    Ok((scan, timing))
}

/// [`to_scan_timed`] into `scan`, whose beams' buffer is reused; on error `scan` is unchanged.
pub fn to_scan_timed_into(
    scanner: &str,
    instance: &Instance<'_>,
    scan: &mut Scan,
) -> Result<SweepTiming, PipelineError> {
    to_scan_into(scanner, instance, scan)?;
    // to_scan refuses an instance without derived values, so this is the period it used.
    let interbeam_us = instance.derived().map_or(0, |d| d.interbeam_period_us);
    Ok(SweepTiming::last_beam(
        scan.beams.len(),
        f64::from(interbeam_us) * 1e-6,
    ))
}

/// Decodes the beams of an instance into the detector's scan (scanner frame).
pub fn to_scan(scanner: &str, instance: &Instance<'_>) -> Result<Scan, PipelineError> {
    let mut scan = Scan {
        start_angle: 0.0,
        resolution: 0.0,
        beams: Vec::new(),
    };
    to_scan_into(scanner, instance, &mut scan)?;
    Ok(scan)
}

/// [`to_scan`] into `scan`, whose beams' buffer is reused; on error `scan` is unchanged.
pub fn to_scan_into(
    scanner: &str,
    instance: &Instance<'_>,
    scan: &mut Scan,
) -> Result<(), PipelineError> {
    let header = instance.header();
    let scan_number = header.scan_number;
    let derived = instance
        .derived()
        .ok_or_else(|| PipelineError::NoDerivedValues {
            scanner: scanner.to_string(),
            scan_number,
        })?;
    let measurement = instance
        .measurement()
        .ok_or_else(|| PipelineError::NoMeasurement {
            scanner: scanner.to_string(),
            scan_number,
        })?;
    if usize::from(derived.num_beams) != measurement.len() {
        return Err(PipelineError::BeamCountMismatch {
            scanner: scanner.to_string(),
            scan_number,
            derived: derived.num_beams,
            measured: measurement.len(),
        });
    }
    let bad = |field, value: i64, why| PipelineError::BadDerivedValue {
        scanner: scanner.to_string(),
        scan_number,
        field,
        value,
        why,
    };
    if derived.multiplication_factor == 0 {
        return Err(bad(
            "multiplication_factor",
            0,
            "would make every range 0; it must be at least 1",
        ));
    }
    if derived.angular_resolution <= 0 && measurement.len() > 1 {
        return Err(bad(
            "angular_resolution",
            i64::from(derived.angular_resolution),
            "must be positive (beams in order of increasing angle)",
        ));
    }
    let scale = f64::from(derived.multiplication_factor) * 1e-3;
    scan.beams.clear();
    scan.beams.extend(measurement.iter().map(|b| Beam {
        range: f64::from(b.distance) * scale,
        reflectivity: b.reflectivity,
        valid: b.status.valid(),
        infinite: b.status.infinite(),
        glare: b.status.glare(),
        reflector: b.status.reflector(),
    }));
    scan.start_angle = sick_to_rad(derived.start_angle);
    scan.resolution = (f64::from(derived.angular_resolution) / UNITS_PER_DEGREE).to_radians();
    Ok(())
}
