//! A reassembled data-output instance: the header, then the blocks found through its table.
//!
//! [`Instance::parse`] validates the header, every present block's bounds against the instance
//! length, and the contents of the blocks it decodes (derived values, measurement data, general
//! system state), so the accessors afterwards are infallible and never panic.

use thiserror::Error;

use crate::wire::NomResult;
use crate::wire::application::Application;
use crate::wire::data_header::{
    BlockKind, BlockRef, DATA_HEADER_LEN, DataHeader, parse_data_header,
};
use crate::wire::derived::{self, DerivedValues, parse_derived};
use crate::wire::intrusion::Intrusion;
use crate::wire::local_io::LocalIo;
use crate::wire::measurement::{self, Measurement, MeasurementProblem, parse_measurement};
use crate::wire::system_state::{self, GeneralSystemState, parse_system_state};

pub use crate::wire::measurement::{BeamRecord, BeamStatus};

/// Why an instance was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum InstanceError {
    /// Shorter than the data-output header.
    #[error("instance truncated: {found} bytes, the data-output header needs {needed}")]
    HeaderTruncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// A present block starts inside the 56-byte header.
    #[error("{block} block at offset {offset} (size {size}) overlaps the data-output header")]
    BlockInHeader {
        /// Which block.
        block: BlockKind,
        /// Offset from the table.
        offset: u16,
        /// Size from the table.
        size: u16,
    },
    /// A present block ends past the end of the instance.
    #[error(
        "{block} block at offset {offset} with size {size} ends past the instance length {instance_len}"
    )]
    BlockOutOfBounds {
        /// Which block.
        block: BlockKind,
        /// Offset from the table.
        offset: u16,
        /// Size from the table.
        size: u16,
        /// Length of the instance.
        instance_len: usize,
    },
    /// A fixed-size block is smaller than its fields.
    #[error("{block} block is {size} bytes, needs at least {needed}")]
    BlockTooShort {
        /// Which block.
        block: BlockKind,
        /// Size from the table.
        size: u16,
        /// Bytes the fields need.
        needed: usize,
    },
    /// The beam count announces more records than the measurement block holds.
    #[error("measurement block of {size} bytes announces {beams} beams, which need {needed} bytes")]
    MeasurementTruncated {
        /// The beam count at the start of the block.
        beams: u32,
        /// 4 + 4 × beams.
        needed: usize,
        /// Size from the table.
        size: u16,
    },
}

/// What [`Instance::parse`] found in an instance, without borrowing its bytes: kept beside them
/// (e.g. sent with them to another thread), it gives the same view again through
/// [`Instance::with_layout`] without a second validation.
#[derive(Debug, Clone, Copy)]
pub struct InstanceLayout {
    len: usize,
    header: DataHeader,
    derived: Option<DerivedValues>,
    /// Bytes of beam records after the measurement block's count prefix.
    measurement: Option<usize>,
    system_state: Option<GeneralSystemState>,
}

impl InstanceLayout {
    /// The data-output header, including the block table.
    pub fn header(&self) -> &DataHeader {
        &self.header
    }
}

/// A validated, zero-copy view of one data-output instance.
#[derive(Debug, Clone, Copy)]
pub struct Instance<'a> {
    bytes: &'a [u8],
    header: DataHeader,
    derived: Option<DerivedValues>,
    measurement: Option<Measurement<'a>>,
    system_state: Option<GeneralSystemState>,
}

/// Returns the block's bytes, or `None` when absent, after the bounds checks every block gets.
fn locate(bytes: &[u8], kind: BlockKind, r: BlockRef) -> Result<Option<&[u8]>, InstanceError> {
    if !r.is_present() {
        return Ok(None);
    }
    if usize::from(r.offset) < DATA_HEADER_LEN {
        return Err(InstanceError::BlockInHeader {
            block: kind,
            offset: r.offset,
            size: r.size,
        });
    }
    match bytes.get(usize::from(r.offset)..r.end()) {
        Some(b) => Ok(Some(b)),
        None => Err(InstanceError::BlockOutOfBounds {
            block: kind,
            offset: r.offset,
            size: r.size,
            instance_len: bytes.len(),
        }),
    }
}

fn too_short(block: BlockKind, size: usize, needed: usize) -> InstanceError {
    InstanceError::BlockTooShort {
        block,
        size: size as u16,
        needed,
    }
}

/// Decodes a fixed-layout block, when present, refusing one shorter than its `min` bytes.
fn fixed<T>(
    bytes: &[u8],
    kind: BlockKind,
    r: BlockRef,
    min: usize,
    parse: impl Fn(&[u8]) -> NomResult<'_, T>,
) -> Result<Option<T>, InstanceError> {
    let Some(b) = locate(bytes, kind, r)? else {
        return Ok(None);
    };
    if b.len() < min {
        return Err(too_short(kind, b.len(), min));
    }
    parse(b)
        .map(|(_, v)| Some(v))
        .map_err(|_| too_short(kind, b.len(), min))
}

impl<'a> Instance<'a> {
    /// Validates `bytes` as one complete instance.
    pub fn parse(bytes: &'a [u8]) -> Result<Instance<'a>, InstanceError> {
        let truncated = InstanceError::HeaderTruncated {
            needed: DATA_HEADER_LEN,
            found: bytes.len(),
        };
        if bytes.len() < DATA_HEADER_LEN {
            return Err(truncated);
        }
        let (_, header) = parse_data_header(bytes).map_err(|_| truncated)?;
        let t = header.blocks;
        for kind in BlockKind::ALL {
            locate(bytes, kind, t.get(kind))?;
        }

        let derived = fixed(
            bytes,
            BlockKind::DerivedValues,
            t.derived_values,
            derived::MIN_LEN,
            parse_derived,
        )?;
        let system_state = fixed(
            bytes,
            BlockKind::GeneralSystemState,
            t.general_system_state,
            system_state::LEN,
            parse_system_state,
        )?;
        let measurement = match locate(bytes, BlockKind::MeasurementData, t.measurement_data)? {
            None => None,
            Some(b) => Some(parse_measurement(b).map_err(|p| match p {
                MeasurementProblem::NoCount => {
                    too_short(BlockKind::MeasurementData, b.len(), measurement::COUNT_LEN)
                }
                MeasurementProblem::Short { beams, needed } => {
                    InstanceError::MeasurementTruncated {
                        beams,
                        needed,
                        size: b.len() as u16,
                    }
                }
            })?),
        };
        Ok(Instance {
            bytes,
            header,
            derived,
            measurement,
            system_state,
        })
    }

    /// What was found, to view the same bytes again with [`Instance::with_layout`].
    pub fn layout(&self) -> InstanceLayout {
        InstanceLayout {
            len: self.bytes.len(),
            header: self.header,
            derived: self.derived,
            measurement: self.measurement.map(|m| m.as_bytes().len()),
            system_state: self.system_state,
        }
    }

    /// The view of `bytes` that `layout` describes, when `layout` is the [`Instance::layout`]
    /// of these same bytes. Bytes of another length than the instance it came from are parsed
    /// afresh (so any bytes give a validated view, never a panic).
    pub fn with_layout(
        bytes: &'a [u8],
        layout: &InstanceLayout,
    ) -> Result<Instance<'a>, InstanceError> {
        if bytes.len() != layout.len {
            return Instance::parse(bytes);
        }
        let measurement = match layout.measurement {
            None => None,
            Some(n) => {
                let start = usize::from(layout.header.blocks.measurement_data.offset)
                    + measurement::COUNT_LEN;
                match start.checked_add(n).and_then(|end| bytes.get(start..end)) {
                    Some(beams) => Some(Measurement::from_records(beams)),
                    None => return Instance::parse(bytes),
                }
            }
        };
        Ok(Instance {
            bytes,
            header: layout.header,
            derived: layout.derived,
            measurement,
            system_state: layout.system_state,
        })
    }

    /// The whole instance as received.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }
    /// The data-output header, including the block table.
    pub fn header(&self) -> &DataHeader {
        &self.header
    }
    /// The derived values, when the block is present.
    pub fn derived(&self) -> Option<DerivedValues> {
        self.derived
    }
    /// The beams, when the measurement block is present.
    pub fn measurement(&self) -> Option<Measurement<'a>> {
        self.measurement
    }
    /// The general system state, when present.
    pub fn system_state(&self) -> Option<GeneralSystemState> {
        self.system_state
    }
    fn block(&self, kind: BlockKind) -> Option<&'a [u8]> {
        let r = self.header.blocks.get(kind);
        if !r.is_present() {
            return None;
        }
        self.bytes.get(usize::from(r.offset)..r.end())
    }
    /// The intrusion block (kept raw, records decoded lazily), when present.
    pub fn intrusion(&self) -> Option<Intrusion<'a>> {
        self.block(BlockKind::IntrusionData).map(Intrusion::new)
    }
    /// The application block (kept raw, agreed fields decoded), when present.
    pub fn application(&self) -> Option<Application<'a>> {
        self.block(BlockKind::ApplicationData).map(Application::new)
    }
    /// The local I/O block (raw), when present.
    pub fn local_io(&self) -> Option<LocalIo<'a>> {
        self.block(BlockKind::LocalIo).map(LocalIo::new)
    }
    /// The raw bytes of any present block.
    pub fn block_bytes(&self, kind: BlockKind) -> Option<&'a [u8]> {
        self.block(kind)
    }
}
