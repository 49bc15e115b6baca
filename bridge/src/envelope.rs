//! What travels over Zenoh with each message: the message's own bytes (its `#[repr(C)]` layout,
//! header with sequence number and stamp included), its versioned type name as the encoding's
//! schema (`application/octet-stream;rtcd.ConveyorSensors.v1`), and an attachment with the
//! format's version and the age the message had when the sending bridge took it. The receiving
//! bridge refuses, and counts, a message whose type name, size or attachment differs from what
//! its route carries.

// The bytes are the sender's memory layout: both hosts must agree on byte order.
#[cfg(not(target_endian = "little"))]
compile_error!("rtcd-bridge relays messages in their in-memory layout: little-endian hosts only");

/// The attachment's format. A bridge refuses attachments of another version.
pub const ENVELOPE_VERSION: u32 = 1;

/// Bytes of the attachment: version (u32), reserved (u32), age at departure (u64, ns).
pub const ATTACHMENT_BYTES: usize = 16;

/// The attachment of a message that left `age_at_departure_ns` after its stamp.
pub fn attachment(age_at_departure_ns: u64) -> [u8; ATTACHMENT_BYTES] {
    let mut a = [0u8; ATTACHMENT_BYTES];
    a[..4].copy_from_slice(&ENVELOPE_VERSION.to_le_bytes());
    a[8..].copy_from_slice(&age_at_departure_ns.to_le_bytes());
    a
}

/// Why a relayed message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Refusal {
    /// Another (or no) type name: a bridge of another version, or a publisher that is not one.
    TypeName,
    /// Not the size of the route's type.
    Size,
    /// No attachment, or one of another format.
    Attachment,
}

impl Refusal {
    pub const ALL: [Refusal; 3] = [Refusal::TypeName, Refusal::Size, Refusal::Attachment];

    pub const fn as_str(self) -> &'static str {
        match self {
            Refusal::TypeName => "type name",
            Refusal::Size => "size",
            Refusal::Attachment => "attachment",
        }
    }
}

/// The MIME type every relayed message is sent as; its schema is the versioned type name.
pub const MIME: &str = "application/octet-stream";

/// Checks an arrived message against its route's type (`type_name`, `size` bytes) and returns
/// the age it had at departure. `encoding` is the message's Zenoh encoding as text
/// (`application/octet-stream;rtcd.ConveyorSensors.v1`).
pub fn check(
    encoding: &str,
    type_name: &str,
    payload_len: usize,
    size: usize,
    attachment: Option<&[u8]>,
) -> Result<u64, Refusal> {
    let schema = encoding
        .strip_prefix(MIME)
        .and_then(|rest| rest.strip_prefix(';'));
    if schema != Some(type_name) {
        return Err(Refusal::TypeName);
    }
    if payload_len != size {
        return Err(Refusal::Size);
    }
    let a = attachment.ok_or(Refusal::Attachment)?;
    if a.len() != ATTACHMENT_BYTES || a[..4] != ENVELOPE_VERSION.to_le_bytes() {
        return Err(Refusal::Attachment);
    }
    let mut age = [0u8; 8];
    age.copy_from_slice(&a[8..]);
    Ok(u64::from_le_bytes(age))
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: &str = "rtcd.ConveyorSensors.v1";
    const E: &str = "application/octet-stream;rtcd.ConveyorSensors.v1";

    #[test]
    fn a_matching_message_gives_its_age() {
        let a = attachment(123_456);
        assert_eq!(check(E, T, 56, 56, Some(&a)), Ok(123_456));
    }

    #[test]
    fn each_mismatch_is_refused_for_its_own_reason() {
        let a = attachment(1);
        let v2 = "application/octet-stream;rtcd.ConveyorSensors.v2";
        assert_eq!(check(v2, T, 56, 56, Some(&a)), Err(Refusal::TypeName));
        assert_eq!(check(MIME, T, 56, 56, Some(&a)), Err(Refusal::TypeName));
        let text = "text/plain;rtcd.ConveyorSensors.v1";
        assert_eq!(check(text, T, 56, 56, Some(&a)), Err(Refusal::TypeName));
        assert_eq!(check(E, T, 55, 56, Some(&a)), Err(Refusal::Size));
        assert_eq!(check(E, T, 56, 56, None), Err(Refusal::Attachment));
        let mut other = a;
        other[0] = 2;
        assert_eq!(check(E, T, 56, 56, Some(&other)), Err(Refusal::Attachment));
        assert_eq!(check(E, T, 56, 56, Some(&a[..8])), Err(Refusal::Attachment));
    }
}
