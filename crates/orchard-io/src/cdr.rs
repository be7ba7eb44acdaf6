//! CDR encoding of ROS 2 messages (XCDR1, little endian), as ROS 2 middleware puts them on the
//! wire and rosbag2 stores them.
//!
//! A serialized message starts with the 4-byte encapsulation header `00 01 00 00` (CDR, little
//! endian) followed by the fields in declaration order; each primitive is aligned to its own size
//! counted from the end of the encapsulation header. Strings are a `u32` length that includes a
//! trailing NUL, the bytes and the NUL; sequences are a `u32` element count and the elements;
//! fixed-size arrays are the elements alone, with no length.

use serde::de::DeserializeOwned;
use serde::Serialize;

/// Serializes a message to CDR bytes including the encapsulation header.
pub fn encode<M: Serialize>(msg: &M) -> Result<Vec<u8>, ::cdr::Error> {
    ::cdr::serialize::<_, _, ::cdr::CdrLe>(msg, ::cdr::Infinite)
}

/// Deserializes a message from CDR bytes that start with the encapsulation header.
///
/// Both byte orders are accepted; trailing padding after the last field is ignored.
pub fn decode<M: DeserializeOwned>(bytes: &[u8]) -> Result<M, ::cdr::Error> {
    ::cdr::deserialize_from(bytes, ::cdr::Infinite)
}

/// Serde helpers for fixed-size arrays of any length (`#[serde(with = "fixed_array")]`).
///
/// They go through serde's tuple form, which CDR writes with no length prefix, as ROS does for
/// `float64[36]` and similar fields. Serde itself only covers arrays up to 32 elements.
pub mod fixed_array {
    use std::fmt;
    use std::marker::PhantomData;

    use serde::de::{Deserialize, Deserializer, Error, SeqAccess, Visitor};
    use serde::ser::{Serialize, SerializeTuple, Serializer};

    /// Serializes `[T; N]` as an N-tuple.
    pub fn serialize<S, T, const N: usize>(arr: &[T; N], s: S) -> Result<S::Ok, S::Error>
    where
        S: Serializer,
        T: Serialize,
    {
        let mut t = s.serialize_tuple(N)?;
        for x in arr {
            t.serialize_element(x)?;
        }
        t.end()
    }

    /// Deserializes `[T; N]` from an N-tuple.
    pub fn deserialize<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de> + Copy + Default,
    {
        struct ArrayVisitor<T, const N: usize>(PhantomData<T>);

        impl<'de, T, const N: usize> Visitor<'de> for ArrayVisitor<T, N>
        where
            T: Deserialize<'de> + Copy + Default,
        {
            type Value = [T; N];

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "an array of {N} elements")
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[T; N], A::Error> {
                let mut out = [T::default(); N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }

        d.deserialize_tuple(N, ArrayVisitor::<T, N>(PhantomData))
    }
}

/// Serde helpers for `string` fields (`#[serde(with = "ros_string")]`).
///
/// Serializing is the plain CDR string. Deserializing reads the same bytes as a sequence of
/// octets, so a corrupt length prefix fails at the end of the input instead of allocating up to
/// 4 GiB first; the trailing NUL is removed and the rest must be UTF-8.
pub mod ros_string {
    use serde::de::{Deserialize, Deserializer, Error};
    use serde::ser::Serializer;

    /// Serializes a CDR string.
    pub fn serialize<S: Serializer>(v: &str, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(v)
    }

    /// Deserializes a CDR string.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
        let mut bytes = Vec::<u8>::deserialize(d)?;
        if bytes.last() == Some(&0) {
            bytes.pop();
        }
        String::from_utf8(bytes).map_err(|e| D::Error::custom(format!("string is not UTF-8: {e}")))
    }
}

/// Serde helpers for `string[]` fields (`#[serde(with = "ros_string_seq")]`), with the
/// guarantees of [`ros_string`].
pub mod ros_string_seq {
    use serde::de::{Deserialize, Deserializer};
    use serde::ser::{Serialize, Serializer};

    #[derive(serde::Deserialize)]
    struct Item(#[serde(with = "super::ros_string")] String);

    /// Serializes a CDR sequence of strings.
    pub fn serialize<S: Serializer>(v: &[String], s: S) -> Result<S::Ok, S::Error> {
        v.serialize(s)
    }

    /// Deserializes a CDR sequence of strings.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<String>, D::Error> {
        Ok(Vec::<Item>::deserialize(d)?
            .into_iter()
            .map(|i| i.0)
            .collect())
    }
}

/// Serde helpers for `uint8[]` fields such as image data (`#[serde(with = "byte_seq")]`).
///
/// Serializing writes the bytes in one piece (the same wire format as a sequence of octets:
/// a `u32` count and the bytes). Deserializing reads them as a sequence, so a corrupt count
/// fails at the end of the input instead of allocating up to 4 GiB first.
pub mod byte_seq {
    use serde::de::{Deserialize, Deserializer};
    use serde::ser::Serializer;

    /// Serializes a CDR octet sequence.
    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(v)
    }

    /// Deserializes a CDR octet sequence.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        Vec::<u8>::deserialize(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::*;

    #[test]
    fn header_layout() {
        let h = Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "a".into(),
        };
        let bytes = encode(&h).unwrap();
        assert_eq!(
            bytes,
            [
                0x00, 0x01, 0x00, 0x00, // encapsulation: CDR little endian
                1, 0, 0, 0, // sec
                2, 0, 0, 0, // nanosec
                2, 0, 0, 0, // frame_id length incl. NUL
                b'a', 0, // "a\0"
            ]
        );
        assert_eq!(decode::<Header>(&bytes).unwrap(), h);
    }

    #[test]
    fn string_message_layout() {
        let bytes = encode(&StringMsg { data: "hi".into() }).unwrap();
        assert_eq!(bytes, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
        let empty = encode(&StringMsg::default()).unwrap();
        assert_eq!(empty, [0, 1, 0, 0, 1, 0, 0, 0, 0]);
    }

    #[test]
    fn alignment_is_counted_after_the_encapsulation_header() {
        // Header "a" ends at offset 14; the f32 fields of LaserScan align to 16.
        let scan = LaserScan {
            header: Header {
                stamp: Time { sec: 0, nanosec: 0 },
                frame_id: "a".into(),
            },
            angle_min: 1.0,
            ranges: vec![2.0],
            ..Default::default()
        };
        let bytes = encode(&scan).unwrap();
        let body = &bytes[4..];
        assert_eq!(&body[14..16], &[0, 0]); // padding
        assert_eq!(&body[16..20], &1.0f32.to_le_bytes());
        // 7 f32 fields end at 44; ranges: count 1 then 2.0; intensities: count 0.
        assert_eq!(&body[44..48], &1u32.to_le_bytes());
        assert_eq!(&body[48..52], &2.0f32.to_le_bytes());
        assert_eq!(&body[52..56], &0u32.to_le_bytes());
        assert_eq!(body.len(), 56);

        // PoseStamped: Header "a" ends at 14; the f64 pose aligns to 16.
        let ps = PoseStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: "a".into(),
            },
            pose: Pose {
                position: Point {
                    x: 3.0,
                    y: 0.0,
                    z: 0.0,
                },
                ..Default::default()
            },
        };
        let body = encode(&ps).unwrap()[4..].to_vec();
        assert_eq!(body.len(), 16 + 7 * 8);
        assert_eq!(&body[16..24], &3.0f64.to_le_bytes());
        assert_eq!(&body[64..72], &1.0f64.to_le_bytes()); // w of the identity rotation
    }

    #[test]
    fn fixed_array_has_no_length_prefix() {
        let mut c = PoseWithCovariance::default();
        c.covariance[0] = 5.0;
        c.covariance[35] = 7.0;
        let bytes = encode(&c).unwrap();
        assert_eq!(bytes.len(), 4 + 7 * 8 + 36 * 8);
        assert_eq!(&bytes[4 + 56..4 + 64], &5.0f64.to_le_bytes());
        assert_eq!(&bytes[bytes.len() - 8..], &7.0f64.to_le_bytes());
        assert_eq!(decode::<PoseWithCovariance>(&bytes).unwrap(), c);
    }

    #[test]
    fn huge_string_length_fails_without_allocating() {
        let mut bytes = encode(&StringMsg { data: "abc".into() }).unwrap();
        bytes[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<StringMsg>(&bytes).is_err());
        let mut js = encode(&JointState {
            name: vec!["a".into()],
            ..Default::default()
        })
        .unwrap();
        // Header "" ends at 13; the name count aligns to 16, the first name's length follows.
        js[4 + 16..4 + 20].copy_from_slice(&1u32.to_le_bytes());
        js[4 + 20..4 + 24].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        assert!(decode::<JointState>(&js).is_err());
    }

    #[test]
    fn strings_without_terminator_and_bad_utf8() {
        // Some writers send an empty string as length 0.
        assert_eq!(
            decode::<StringMsg>(&[0, 1, 0, 0, 0, 0, 0, 0]).unwrap().data,
            ""
        );
        assert!(decode::<StringMsg>(&[0, 1, 0, 0, 2, 0, 0, 0, 0xFF, 0]).is_err());
        let names = JointState {
            name: vec!["l".into(), "".into(), "rr".into()],
            ..Default::default()
        };
        assert_eq!(
            decode::<JointState>(&encode(&names).unwrap()).unwrap(),
            names
        );
    }

    #[test]
    fn truncated_input_is_an_error() {
        let bytes = encode(&Header::new(orchard_core::Stamp(5), "base_link")).unwrap();
        for n in 0..bytes.len() {
            assert!(decode::<Header>(&bytes[..n]).is_err(), "{n}");
        }
    }
}
