//! The measurement data block: a u32 beam count, then 4 bytes per beam (sick-protocol.md §4).

use super::le32;

/// Length of the beam-count prefix.
pub const COUNT_LEN: usize = 4;
/// Bytes per beam record.
pub const BEAM_LEN: usize = 4;

/// The status byte of a beam: a newtype so that reserved bits are kept as data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct BeamStatus(pub u8);

impl BeamStatus {
    /// Bit 0: the distance is a valid measurement.
    pub const VALID: BeamStatus = BeamStatus(0x01);
    /// Bit 1: no echo (Rust port: "NoReflection").
    pub const INFINITE: BeamStatus = BeamStatus(0x02);
    /// Bit 2: dazzled.
    pub const GLARE: BeamStatus = BeamStatus(0x04);
    /// Bit 3: a retro-reflector was detected.
    pub const REFLECTOR: BeamStatus = BeamStatus(0x08);
    /// Bit 4: contamination error.
    pub const CONTAMINATION: BeamStatus = BeamStatus(0x10);
    /// Bit 5: contamination warning.
    pub const CONTAMINATION_WARNING: BeamStatus = BeamStatus(0x20);

    /// Whether every bit of `flags` is set.
    pub fn contains(self, flags: BeamStatus) -> bool {
        self.0 & flags.0 == flags.0
    }
    /// Bit 0.
    pub fn valid(self) -> bool {
        self.contains(Self::VALID)
    }
    /// Bit 1.
    pub fn infinite(self) -> bool {
        self.contains(Self::INFINITE)
    }
    /// Bit 2.
    pub fn glare(self) -> bool {
        self.contains(Self::GLARE)
    }
    /// Bit 3.
    pub fn reflector(self) -> bool {
        self.contains(Self::REFLECTOR)
    }
    /// Bit 4.
    pub fn contamination(self) -> bool {
        self.contains(Self::CONTAMINATION)
    }
    /// Bit 5.
    pub fn contamination_warning(self) -> bool {
        self.contains(Self::CONTAMINATION_WARNING)
    }
}

impl core::ops::BitOr for BeamStatus {
    type Output = BeamStatus;
    fn bitor(self, rhs: BeamStatus) -> BeamStatus {
        BeamStatus(self.0 | rhs.0)
    }
}

/// One beam as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct BeamRecord {
    /// Raw distance; millimetres when the multiplication factor is 1.
    pub distance: u16,
    /// Reflectivity (RSSI).
    pub reflectivity: u8,
    /// Status bits.
    pub status: BeamStatus,
}

impl BeamRecord {
    /// Appends the 4-byte record to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.distance.to_le_bytes());
        out.push(self.reflectivity);
        out.push(self.status.0);
    }
}

/// Zero-copy view over the beam records of a validated measurement block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Measurement<'a> {
    /// Exactly `4 × len()` bytes of beam records.
    beams: &'a [u8],
}

/// Why a measurement block is unusable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum MeasurementProblem {
    /// Shorter than the count prefix.
    NoCount,
    /// The count announces more beams than the block holds.
    Short { beams: u32, needed: usize },
}

/// Decodes one `BEAM_LEN`-byte record.
fn record(rec: &[u8; BEAM_LEN]) -> BeamRecord {
    BeamRecord {
        distance: u16::from_le_bytes([rec[0], rec[1]]),
        reflectivity: rec[2],
        status: BeamStatus(rec[3]),
    }
}

/// Validates a block (which may be longer than needed) and returns the view.
pub(crate) fn parse_measurement(block: &[u8]) -> Result<Measurement<'_>, MeasurementProblem> {
    if block.len() < COUNT_LEN {
        return Err(MeasurementProblem::NoCount);
    }
    let beams = le32(block, 0);
    let needed = (beams as usize)
        .checked_mul(BEAM_LEN)
        .and_then(|n| n.checked_add(COUNT_LEN))
        .unwrap_or(usize::MAX);
    match block.get(COUNT_LEN..needed) {
        Some(records) => Ok(Measurement { beams: records }),
        None => Err(MeasurementProblem::Short { beams, needed }),
    }
}

impl<'a> Measurement<'a> {
    /// The view of records a validated block held (the caller cut them out of it before).
    pub(crate) fn from_records(beams: &'a [u8]) -> Self {
        Measurement { beams }
    }
    /// Number of beams.
    pub fn len(&self) -> usize {
        self.beams.len() / BEAM_LEN
    }
    /// Whether the block holds no beams.
    pub fn is_empty(&self) -> bool {
        self.beams.is_empty()
    }
    /// Beam `i`, or `None` past the end.
    pub fn get(&self, i: usize) -> Option<BeamRecord> {
        let at = i.checked_mul(BEAM_LEN)?;
        self.beams.get(at..)?.first_chunk::<BEAM_LEN>().map(record)
    }
    /// All beams in index order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = BeamRecord> + 'a {
        // Arrays, not slices: no length check per record.
        self.beams.as_chunks::<BEAM_LEN>().0.iter().map(record)
    }
    /// The raw beam records (4 bytes each), without the count prefix.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.beams
    }
}

/// Appends a complete measurement block (count + records) for `beams` to `out`.
pub fn encode_measurement(beams: &[BeamRecord], out: &mut Vec<u8>) {
    out.extend_from_slice(&(beams.len() as u32).to_le_bytes());
    for b in beams {
        b.encode(out);
    }
}
