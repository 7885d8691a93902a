//! Owned, encodable instances and datagram fragmentation, used by the fake scanner, fixture
//! generators and tests. What this module writes is exactly what [`crate::instance`] parses.

use thiserror::Error;

use crate::datagram::{DatagramHeader, HEADER_LEN, VERSION_MAJOR, VERSION_MINOR};
use crate::instance::Instance;
use crate::wire::data_header::{BlockKind, BlockRef, BlockTable, DATA_HEADER_LEN, DataHeader};
use crate::wire::derived::DerivedValues;
use crate::wire::measurement::{BeamRecord, encode_measurement};
use crate::wire::system_state::GeneralSystemState;

/// Where the blocks go inside the instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Layout {
    /// Header, then the present blocks back to back, nothing after the last one.
    #[default]
    Contiguous,
    /// What a real nanoScan3 sends: 20 reserved bytes after the header (first block at 76),
    /// 4 padding bytes after the system state and derived values, 12 after the measurement
    /// data, 4 after intrusion and application data, and 4 at the end of the instance. With
    /// 1651 beams this gives GSS@76/16, derived@96/24, measurement@124/6608, local I/O@6744/64
    /// and a total of 6812 bytes (6748 without local I/O).
    NanoScan3,
}

impl Layout {
    /// Bytes between the end of the header and the first block.
    fn after_header(self) -> usize {
        match self {
            Layout::Contiguous => 0,
            Layout::NanoScan3 => 20,
        }
    }
    /// Padding after a block of this kind.
    fn after_block(self, kind: BlockKind) -> usize {
        match (self, kind) {
            (Layout::Contiguous, _) => 0,
            (Layout::NanoScan3, BlockKind::MeasurementData) => 12,
            (Layout::NanoScan3, BlockKind::LocalIo) => 0,
            (Layout::NanoScan3, _) => 4,
        }
    }
    /// Padding at the end of the instance.
    fn trailer(self) -> usize {
        match self {
            Layout::Contiguous => 0,
            Layout::NanoScan3 => 4,
        }
    }
}

/// Why an owned instance cannot be encoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The block table holds u16 offsets and sizes.
    #[error("{block} block of {size} bytes at offset {offset} does not fit the u16 block table")]
    BlockTooLarge {
        /// Which block.
        block: BlockKind,
        /// Where it would start.
        offset: usize,
        /// Its size.
        size: usize,
    },
}

/// An owned instance: the header fields and the blocks to write.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct OwnedInstance {
    /// Header fields; `header.blocks` is ignored and recomputed by the encoder.
    pub header: DataHeader,
    /// The general system state block.
    pub system_state: Option<GeneralSystemState>,
    /// The derived values block.
    pub derived: Option<DerivedValues>,
    /// The measurement block's beams.
    pub beams: Option<Vec<BeamRecord>>,
    /// Raw intrusion block bytes (see [`crate::wire::intrusion::encode_intrusion`]).
    pub intrusion: Option<Vec<u8>>,
    /// Raw application block bytes.
    pub application: Option<Vec<u8>>,
    /// Raw local I/O block bytes.
    pub local_io: Option<Vec<u8>>,
    /// Where the blocks go.
    pub layout: Layout,
}

/// The name the brief also uses for [`OwnedInstance`].
pub type InstanceBuilder = OwnedInstance;

impl OwnedInstance {
    /// Copies a parsed instance (blocks as they were; padding is not kept, pick a layout).
    pub fn from_instance(instance: &Instance<'_>, layout: Layout) -> Self {
        OwnedInstance {
            header: *instance.header(),
            system_state: instance.system_state(),
            derived: instance.derived(),
            beams: instance.measurement().map(|m| m.iter().collect()),
            intrusion: instance.intrusion().map(|b| b.as_bytes().to_vec()),
            application: instance.application().map(|b| b.as_bytes().to_vec()),
            local_io: instance.local_io().map(|b| b.as_bytes().to_vec()),
            layout,
        }
    }

    /// Encodes the instance; fails only when a block does not fit the u16 block table.
    pub fn try_encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut blocks: Vec<(BlockKind, Vec<u8>)> = Vec::with_capacity(6);
        if let Some(s) = &self.system_state {
            let mut b = Vec::with_capacity(16);
            s.encode(&mut b);
            blocks.push((BlockKind::GeneralSystemState, b));
        }
        if let Some(d) = &self.derived {
            let mut b = Vec::with_capacity(24);
            d.encode(&mut b);
            blocks.push((BlockKind::DerivedValues, b));
        }
        if let Some(beams) = &self.beams {
            let mut b = Vec::with_capacity(4 + 4 * beams.len());
            encode_measurement(beams, &mut b);
            blocks.push((BlockKind::MeasurementData, b));
        }
        for (kind, raw) in [
            (BlockKind::IntrusionData, &self.intrusion),
            (BlockKind::ApplicationData, &self.application),
            (BlockKind::LocalIo, &self.local_io),
        ] {
            if let Some(raw) = raw {
                blocks.push((kind, raw.clone()));
            }
        }

        let mut table = BlockTable::default();
        let mut at = DATA_HEADER_LEN + self.layout.after_header();
        for (kind, b) in &blocks {
            let (Ok(offset), Ok(size)) = (u16::try_from(at), u16::try_from(b.len())) else {
                return Err(EncodeError::BlockTooLarge {
                    block: *kind,
                    offset: at,
                    size: b.len(),
                });
            };
            // An empty block cannot be told from an absent one on the wire; write it as absent.
            *table.get_mut(*kind) = if size == 0 {
                BlockRef::ABSENT
            } else {
                BlockRef { offset, size }
            };
            at += b.len() + self.layout.after_block(*kind);
        }
        let total = at + self.layout.trailer();

        let mut out = Vec::with_capacity(total);
        let mut header = self.header;
        header.blocks = table;
        header.encode(&mut out);
        out.resize(DATA_HEADER_LEN + self.layout.after_header(), 0);
        for (kind, b) in &blocks {
            out.extend_from_slice(b);
            out.resize(out.len() + self.layout.after_block(*kind), 0);
        }
        out.resize(total, 0);
        Ok(out)
    }

    /// Encodes the instance.
    ///
    /// # Panics
    /// When a block is larger than 65 535 bytes or starts past offset 65 535 (the block table
    /// is u16); use [`OwnedInstance::try_encode`] for sizes that come from outside.
    pub fn encode(&self) -> Vec<u8> {
        match self.try_encode() {
            Ok(v) => v,
            Err(e) => panic!("OwnedInstance::encode: {e}"),
        }
    }
}

/// Splits an encoded instance into whole datagrams (24-byte header + at most `max_payload`
/// bytes), in offset order, with protocol version 1.0. A `max_payload` of 0 is treated as 1.
pub fn fragment(instance: &[u8], identification: u32, max_payload: usize) -> Vec<Vec<u8>> {
    let max_payload = max_payload.max(1);
    let total_length = instance.len() as u32;
    instance
        .chunks(max_payload)
        .enumerate()
        .map(|(k, chunk)| {
            let mut d = Vec::with_capacity(HEADER_LEN + chunk.len());
            DatagramHeader {
                major: VERSION_MAJOR,
                minor: VERSION_MINOR,
                total_length,
                identification,
                fragment_offset: (k * max_payload) as u32,
            }
            .encode(&mut d);
            d.extend_from_slice(chunk);
            d
        })
        .collect()
}
