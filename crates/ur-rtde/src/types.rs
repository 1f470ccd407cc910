//! RTDE field types and values (`ur-interfaces.md` §2.4).

/// A field type as the controller names it in setup replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FieldType {
    Bool,
    Uint8,
    Uint32,
    Uint64,
    Int32,
    Double,
    Vector3d,
    Vector6d,
    Vector6Int32,
    Vector6Uint32,
}

impl FieldType {
    /// Every type, for tables and tests.
    pub const ALL: [FieldType; 10] = [
        Self::Bool,
        Self::Uint8,
        Self::Uint32,
        Self::Uint64,
        Self::Int32,
        Self::Double,
        Self::Vector3d,
        Self::Vector6d,
        Self::Vector6Int32,
        Self::Vector6Uint32,
    ];

    /// The controller's name of the type.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bool => "BOOL",
            Self::Uint8 => "UINT8",
            Self::Uint32 => "UINT32",
            Self::Uint64 => "UINT64",
            Self::Int32 => "INT32",
            Self::Double => "DOUBLE",
            Self::Vector3d => "VECTOR3D",
            Self::Vector6d => "VECTOR6D",
            Self::Vector6Int32 => "VECTOR6INT32",
            Self::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// The type of a name from a setup reply.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Bytes on the wire.
    pub fn wire_size(self) -> usize {
        match self {
            Self::Bool | Self::Uint8 => 1,
            Self::Uint32 | Self::Int32 => 4,
            Self::Uint64 | Self::Double => 8,
            Self::Vector3d | Self::Vector6Int32 | Self::Vector6Uint32 => 24,
            Self::Vector6d => 48,
        }
    }
}

/// A field value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Bool(bool),
    Uint8(u8),
    Uint32(u32),
    Uint64(u64),
    Int32(i32),
    Double(f64),
    Vector3d([f64; 3]),
    Vector6d([f64; 6]),
    Vector6Int32([i32; 6]),
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// The value's type.
    pub fn field_type(&self) -> FieldType {
        match self {
            Self::Bool(_) => FieldType::Bool,
            Self::Uint8(_) => FieldType::Uint8,
            Self::Uint32(_) => FieldType::Uint32,
            Self::Uint64(_) => FieldType::Uint64,
            Self::Int32(_) => FieldType::Int32,
            Self::Double(_) => FieldType::Double,
            Self::Vector3d(_) => FieldType::Vector3d,
            Self::Vector6d(_) => FieldType::Vector6d,
            Self::Vector6Int32(_) => FieldType::Vector6Int32,
            Self::Vector6Uint32(_) => FieldType::Vector6Uint32,
        }
    }

    /// Appends the big-endian wire form.
    pub(crate) fn write(&self, out: &mut Vec<u8>) {
        match *self {
            Self::Bool(b) => out.push(u8::from(b)),
            Self::Uint8(v) => out.push(v),
            Self::Uint32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Self::Uint64(v) => out.extend_from_slice(&v.to_be_bytes()),
            Self::Int32(v) => out.extend_from_slice(&v.to_be_bytes()),
            Self::Double(v) => out.extend_from_slice(&v.to_be_bytes()),
            Self::Vector3d(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Self::Vector6d(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Self::Vector6Int32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
            Self::Vector6Uint32(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        }
    }

    /// Reads a value of type `t` from exactly `t.wire_size()` bytes.
    pub(crate) fn read(t: FieldType, b: &[u8]) -> Self {
        debug_assert_eq!(b.len(), t.wire_size());
        let f64_at = |i: usize| f64::from_be_bytes(b[8 * i..8 * i + 8].try_into().expect("8 bytes"));
        let i32_at = |i: usize| i32::from_be_bytes(b[4 * i..4 * i + 4].try_into().expect("4 bytes"));
        let u32_at = |i: usize| u32::from_be_bytes(b[4 * i..4 * i + 4].try_into().expect("4 bytes"));
        match t {
            // Anything but 0 is true, as the controller reads it.
            FieldType::Bool => Self::Bool(b[0] != 0),
            FieldType::Uint8 => Self::Uint8(b[0]),
            FieldType::Uint32 => Self::Uint32(u32_at(0)),
            FieldType::Uint64 => Self::Uint64(u64::from_be_bytes(b.try_into().expect("8 bytes"))),
            FieldType::Int32 => Self::Int32(i32_at(0)),
            FieldType::Double => Self::Double(f64_at(0)),
            FieldType::Vector3d => Self::Vector3d(std::array::from_fn(f64_at)),
            FieldType::Vector6d => Self::Vector6d(std::array::from_fn(f64_at)),
            FieldType::Vector6Int32 => Self::Vector6Int32(std::array::from_fn(i32_at)),
            FieldType::Vector6Uint32 => Self::Vector6Uint32(std::array::from_fn(u32_at)),
        }
    }
}
