//! Variables read with 'R','I', and typed values for the ones we use (sick-protocol.md §6.5).
//!
//! Strings are a u16 LE length followed by that many 8-bit characters (decoded as Latin-1, so
//! any byte is a character and nothing is lost).

use thiserror::Error;

/// A variable index (unknown indices kept as data).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct VariableIndex(pub u16);

impl VariableIndex {
    /// Serial number (string).
    pub const SERIAL_NUMBER: VariableIndex = VariableIndex(3);
    /// Firmware version (string).
    pub const FIRMWARE_VERSION: VariableIndex = VariableIndex(4);
    /// Type code (string; drives range and interface type).
    pub const TYPE_CODE: VariableIndex = VariableIndex(13);
    /// Order number (string).
    pub const ORDER_NUMBER: VariableIndex = VariableIndex(14);
    /// Device status (u8).
    pub const DEVICE_STATUS: VariableIndex = VariableIndex(15);
    /// Device name (string).
    pub const DEVICE_NAME: VariableIndex = VariableIndex(17);
    /// Project name (string).
    pub const PROJECT_NAME: VariableIndex = VariableIndex(18);
    /// Configuration metadata: modification and transfer time, checksums ([`ConfigMetadata`]).
    pub const CONFIG_METADATA: VariableIndex = VariableIndex(28);
}

/// Variable 28, the safety configuration's metadata (sick-protocol.md §6.5), as SICK's base
/// driver reads it (little-endian; ROS1 reads the checksums big-endian). Dates are days since
/// 1972-01-01, times milliseconds since midnight, as in the data-output header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConfigMetadata {
    /// Bytes 0–3.
    pub version: [u8; 4],
    /// Byte 4, u16: last modification, date.
    pub modification_date: u16,
    /// Byte 8, u32: last modification, time of day.
    pub modification_time: u32,
    /// Byte 12, u16: last transfer to the device, date.
    pub transfer_date: u16,
    /// Byte 16, u32: last transfer, time of day.
    pub transfer_time: u32,
    /// Byte 36, u32: application checksum.
    pub application_checksum: u32,
    /// Byte 52, u32: overall checksum.
    pub overall_checksum: u32,
    /// Bytes 68–83: integrity hash (MD5 per PyCola).
    pub integrity_hash: [u8; 16],
}

impl ConfigMetadata {
    /// Bytes of the variable's data as encoded (the decoder needs at least
    /// [`ConfigMetadata::MIN_LEN`]).
    pub const LEN: usize = 84;
    /// Bytes up to the overall checksum, the least the decoder accepts (the hash is then zero).
    pub const MIN_LEN: usize = 56;

    /// Decodes the data of variable 28.
    pub fn decode(data: &[u8]) -> Result<ConfigMetadata, VariableError> {
        if data.len() < Self::MIN_LEN {
            return Err(VariableError::Truncated {
                index: VariableIndex::CONFIG_METADATA,
                needed: Self::MIN_LEN,
                found: data.len(),
            });
        }
        let u16_at = |o: usize| u16::from_le_bytes([data[o], data[o + 1]]);
        let u32_at =
            |o: usize| u32::from_le_bytes([data[o], data[o + 1], data[o + 2], data[o + 3]]);
        let mut integrity_hash = [0u8; 16];
        if let Some(h) = data.get(68..84) {
            integrity_hash.copy_from_slice(h);
        }
        Ok(ConfigMetadata {
            version: [data[0], data[1], data[2], data[3]],
            modification_date: u16_at(4),
            modification_time: u32_at(8),
            transfer_date: u16_at(12),
            transfer_time: u32_at(16),
            application_checksum: u32_at(36),
            overall_checksum: u32_at(52),
            integrity_hash,
        })
    }

    /// Appends the 84-byte data (reserved bytes zero).
    pub fn encode(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.resize(start + Self::LEN, 0);
        let d = &mut out[start..];
        d[0..4].copy_from_slice(&self.version);
        d[4..6].copy_from_slice(&self.modification_date.to_le_bytes());
        d[8..12].copy_from_slice(&self.modification_time.to_le_bytes());
        d[12..14].copy_from_slice(&self.transfer_date.to_le_bytes());
        d[16..20].copy_from_slice(&self.transfer_time.to_le_bytes());
        d[36..40].copy_from_slice(&self.application_checksum.to_le_bytes());
        d[52..56].copy_from_slice(&self.overall_checksum.to_le_bytes());
        d[68..84].copy_from_slice(&self.integrity_hash);
    }
}

impl core::fmt::Display for VariableIndex {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The device status byte: PyCola reads 0 as unclear, 3 as normal operation, 8 as serious error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DeviceStatus(pub u8);

impl DeviceStatus {
    /// State unclear (e.g. starting up).
    pub const UNCLEAR: DeviceStatus = DeviceStatus(0);
    /// Normal operation.
    pub const NORMAL_OPERATION: DeviceStatus = DeviceStatus(3);
    /// Serious error.
    pub const SERIOUS_ERROR: DeviceStatus = DeviceStatus(8);
}

/// Interface family named by characters 12–13 of the type code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TypeCodeInterface {
    /// "ZA" / "AA".
    EfiPro,
    /// "IZ".
    EthernetIp,
    /// "PZ" / "LZ".
    Profinet,
    /// "AN".
    NonSafeEthernet,
}

/// The type code string with the facts SICK's driver reads from it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct TypeCode(pub String);

impl TypeCode {
    fn chars(&self, from: usize) -> Option<&str> {
        self.0.get(from..from + 2)
    }
    /// Maximum range in metres from characters 10–11 ("30"/"40"/"55" → 40 m, "90" → 64 m).
    pub fn range_max_m(&self) -> Option<f64> {
        match self.chars(10)? {
            "30" | "40" | "55" => Some(40.0),
            "90" => Some(64.0),
            _ => None,
        }
    }
    /// Interface family from characters 12–13.
    pub fn interface(&self) -> Option<TypeCodeInterface> {
        match self.chars(12)? {
            "ZA" | "AA" => Some(TypeCodeInterface::EfiPro),
            "IZ" => Some(TypeCodeInterface::EthernetIp),
            "PZ" | "LZ" => Some(TypeCodeInterface::Profinet),
            "AN" => Some(TypeCodeInterface::NonSafeEthernet),
            _ => None,
        }
    }
}

/// A decoded variable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum VariableValue {
    /// Index 3.
    SerialNumber(String),
    /// Index 4.
    FirmwareVersion(String),
    /// Index 13.
    TypeCode(TypeCode),
    /// Index 14.
    OrderNumber(String),
    /// Index 15.
    DeviceStatus(DeviceStatus),
    /// Index 17.
    DeviceName(String),
    /// Index 18.
    ProjectName(String),
    /// Index 28.
    ConfigMetadata(ConfigMetadata),
    /// Any other index, raw.
    Other(VariableIndex, Vec<u8>),
}

/// Why a variable's data does not decode.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum VariableError {
    /// The data is shorter than its layout (or its string length) needs.
    #[error("variable {index}: data is {found} bytes, needs {needed}")]
    Truncated {
        /// Which variable.
        index: VariableIndex,
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
}

/// Decodes a u16-length-prefixed string.
pub fn decode_string(index: VariableIndex, data: &[u8]) -> Result<String, VariableError> {
    let short = |needed| VariableError::Truncated {
        index,
        needed,
        found: data.len(),
    };
    let [a, b, rest @ ..] = data else {
        return Err(short(2));
    };
    let len = usize::from(u16::from_le_bytes([*a, *b]));
    let chars = rest.get(..len).ok_or(short(2 + len))?;
    Ok(chars.iter().map(|&c| char::from(c)).collect())
}

/// Encodes a string as u16 LE length + Latin-1 bytes (characters above U+00FF become '?',
/// and strings are cut at 65 535 characters).
pub fn encode_string(s: &str, out: &mut Vec<u8>) {
    let bytes: Vec<u8> = s
        .chars()
        .take(usize::from(u16::MAX))
        .map(|c| u8::try_from(u32::from(c)).unwrap_or(b'?'))
        .collect();
    out.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
    out.extend_from_slice(&bytes);
}

impl VariableValue {
    /// Decodes the data of variable `index` (reply offset 20 onward).
    pub fn decode(index: VariableIndex, data: &[u8]) -> Result<Self, VariableError> {
        let s = || decode_string(index, data);
        Ok(match index {
            VariableIndex::SERIAL_NUMBER => VariableValue::SerialNumber(s()?),
            VariableIndex::FIRMWARE_VERSION => VariableValue::FirmwareVersion(s()?),
            VariableIndex::TYPE_CODE => VariableValue::TypeCode(TypeCode(s()?)),
            VariableIndex::ORDER_NUMBER => VariableValue::OrderNumber(s()?),
            VariableIndex::DEVICE_NAME => VariableValue::DeviceName(s()?),
            VariableIndex::PROJECT_NAME => VariableValue::ProjectName(s()?),
            VariableIndex::CONFIG_METADATA => {
                VariableValue::ConfigMetadata(ConfigMetadata::decode(data)?)
            }
            VariableIndex::DEVICE_STATUS => match data.first() {
                Some(b) => VariableValue::DeviceStatus(DeviceStatus(*b)),
                None => {
                    return Err(VariableError::Truncated {
                        index,
                        needed: 1,
                        found: 0,
                    });
                }
            },
            other => VariableValue::Other(other, data.to_vec()),
        })
    }

    /// The index and data bytes of this value.
    pub fn encode(&self) -> (VariableIndex, Vec<u8>) {
        let mut d = Vec::new();
        let index = match self {
            VariableValue::SerialNumber(s) => {
                encode_string(s, &mut d);
                VariableIndex::SERIAL_NUMBER
            }
            VariableValue::FirmwareVersion(s) => {
                encode_string(s, &mut d);
                VariableIndex::FIRMWARE_VERSION
            }
            VariableValue::TypeCode(t) => {
                encode_string(&t.0, &mut d);
                VariableIndex::TYPE_CODE
            }
            VariableValue::OrderNumber(s) => {
                encode_string(s, &mut d);
                VariableIndex::ORDER_NUMBER
            }
            VariableValue::DeviceName(s) => {
                encode_string(s, &mut d);
                VariableIndex::DEVICE_NAME
            }
            VariableValue::ProjectName(s) => {
                encode_string(s, &mut d);
                VariableIndex::PROJECT_NAME
            }
            VariableValue::DeviceStatus(s) => {
                d.push(s.0);
                VariableIndex::DEVICE_STATUS
            }
            VariableValue::ConfigMetadata(m) => {
                m.encode(&mut d);
                VariableIndex::CONFIG_METADATA
            }
            VariableValue::Other(i, data) => {
                d.extend_from_slice(data);
                *i
            }
        };
        (index, d)
    }

    /// The string of a string-valued variable.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            VariableValue::SerialNumber(s)
            | VariableValue::FirmwareVersion(s)
            | VariableValue::OrderNumber(s)
            | VariableValue::DeviceName(s)
            | VariableValue::ProjectName(s) => Some(s),
            VariableValue::TypeCode(t) => Some(&t.0),
            _ => None,
        }
    }
}
