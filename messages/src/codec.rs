//! The one codec: bincode 2 over serde, fixed-width little-endian integers.
//!
//! Decoding takes untrusted bytes off the bus, so it is bounded in size and
//! rejects trailing bytes: a payload is either exactly one message or an error.

use bincode::config::{self, Configuration, Fixint, Limit, LittleEndian};
use serde::{de::DeserializeOwned, Serialize};

/// Largest message the codec decodes (a roster of many thousand vehicles fits).
pub(crate) const MAX_MESSAGE_BYTES: usize = 16 << 20;

type Config = Configuration<LittleEndian, Fixint, Limit<MAX_MESSAGE_BYTES>>;

const CONFIG: Config = config::standard()
    .with_little_endian()
    .with_fixed_int_encoding()
    .with_limit::<MAX_MESSAGE_BYTES>();

/// A payload that is not a valid message of the expected type.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("malformed payload: {0}")]
    /// Not a message of the expected type.
    Malformed(#[from] bincode::error::DecodeError),
    #[error("malformed payload: {extra} trailing bytes after the message")]
    /// A valid message followed by `extra` more bytes.
    Trailing {
        /// Bytes after the message.
        extra: usize,
    },
}

/// Encodes a message.
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    // Room for a state (44 bytes) up front: growing from empty reallocates
    // four times per message, on the lockstep's critical path.
    let mut bytes = Vec::with_capacity(64);
    bincode::serde::encode_into_std_write(message, &mut bytes, CONFIG)
        .expect("encoding a wire type into a Vec cannot fail");
    bytes
}

/// Decodes exactly one message from `bytes`.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let (message, used) = bincode::serde::decode_from_slice(bytes, CONFIG)?;
    if used != bytes.len() {
        return Err(DecodeError::Trailing {
            extra: bytes.len() - used,
        });
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Command, Control, Observation, Tick, VehicleState};

    #[test]
    fn state_has_the_documented_byte_layout() {
        let state = VehicleState {
            id: 7,
            step: 258,
            t: 25.8,
            x: -1.5,
            v: 33.3,
            a: -5.0,
        };
        let bytes = encode(&state);
        assert_eq!(bytes.len(), VehicleState::ENCODED_LEN);
        assert_eq!(&bytes[0..4], &7u32.to_le_bytes());
        assert_eq!(&bytes[4..12], &258u64.to_le_bytes());
        assert_eq!(&bytes[12..20], &25.8f64.to_le_bytes());
        assert_eq!(&bytes[20..28], &(-1.5f64).to_le_bytes());
        assert_eq!(&bytes[28..36], &33.3f64.to_le_bytes());
        assert_eq!(&bytes[36..44], &(-5.0f64).to_le_bytes());
        assert_eq!(decode::<VehicleState>(&bytes).unwrap(), state);
    }

    #[test]
    fn observation_and_command_have_the_documented_byte_layouts() {
        let observation = Observation {
            id: 3,
            step: 11,
            t: 1.1,
            x: 40.0,
            v: 9.5,
            a: -0.25,
            gap: 12.0,
            predecessor_v: 10.0,
            predecessor_a: 0.5,
            has_leader: true,
            leader_v: 11.0,
            leader_a: 0.125,
            leader_distance: 60.0,
            leader_places: 2,
            has_gap_behind: false,
            gap_behind: 0.0,
        };
        let bytes = encode(&observation);
        assert_eq!(bytes.len(), Observation::ENCODED_LEN);
        let f64_at = |at: usize| f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
        assert_eq!(&bytes[0..4], &3u32.to_le_bytes());
        assert_eq!(&bytes[4..12], &11u64.to_le_bytes());
        let floats: Vec<f64> = (0..7).map(|i| f64_at(12 + 8 * i)).collect();
        assert_eq!(floats, [1.1, 40.0, 9.5, -0.25, 12.0, 10.0, 0.5]);
        assert_eq!(bytes[68], 1);
        assert_eq!((f64_at(69), f64_at(77), f64_at(85)), (11.0, 0.125, 60.0));
        assert_eq!(&bytes[93..97], &2u32.to_le_bytes());
        assert_eq!(bytes[97], 0);
        assert_eq!(f64_at(98), 0.0);
        assert_eq!(decode::<Observation>(&bytes).unwrap(), observation);
        // A flag other than 0 or 1 is malformed.
        let mut flag = bytes.clone();
        flag[68] = 2;
        assert!(decode::<Observation>(&flag).is_err());

        let command = Command {
            step: 11,
            acceleration: -1.5,
        };
        let bytes = encode(&command);
        assert_eq!(bytes.len(), 16);
        assert_eq!(&bytes[0..8], &11u64.to_le_bytes());
        assert_eq!(&bytes[8..16], &(-1.5f64).to_le_bytes());
        assert_eq!(decode::<Command>(&bytes).unwrap(), command);
    }

    #[test]
    fn tick_and_control_round_trip() {
        let tick = Tick { step: 9, t: 0.9 };
        let bytes = encode(&tick);
        assert_eq!(bytes.len(), 16);
        assert_eq!(decode::<Tick>(&bytes).unwrap(), tick);
        for control in [
            Control::Start { steps: 36_000 },
            Control::Stop,
            Control::Error {
                message: "vehicle 4 left at step 12".into(),
            },
        ] {
            assert_eq!(decode::<Control>(&encode(&control)).unwrap(), control);
        }
        // Variant index first, then the fields.
        assert_eq!(encode(&Control::Stop), 1u32.to_le_bytes());
    }

    #[test]
    fn short_long_and_garbage_payloads_are_errors() {
        let bytes = encode(&Tick { step: 1, t: 0.1 });
        assert!(matches!(
            decode::<Tick>(&bytes[..15]),
            Err(DecodeError::Malformed(_))
        ));
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(
            decode::<Tick>(&long),
            Err(DecodeError::Trailing { extra: 1 })
        ));
        assert!(decode::<Control>(&[9, 0, 0, 0]).is_err());
        // A string length far beyond the limit is refused, not allocated.
        let mut huge = 2u32.to_le_bytes().to_vec();
        huge.extend_from_slice(&u64::MAX.to_le_bytes());
        assert!(decode::<Control>(&huge).is_err());
    }
}
