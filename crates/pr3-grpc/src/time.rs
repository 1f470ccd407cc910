//! Times as the API carries them (`google.protobuf.Timestamp`) and as the stores
//! keep them (milliseconds since the Unix epoch).

/// `ms` milliseconds since the Unix epoch as a Timestamp.
pub fn timestamp(ms: i64) -> prost_types::Timestamp {
    prost_types::Timestamp { seconds: ms.div_euclid(1000), nanos: (ms.rem_euclid(1000) * 1_000_000) as i32 }
}

/// A Timestamp in milliseconds since the Unix epoch (sub-millisecond parts dropped).
pub fn millis(timestamp: &prost_types::Timestamp) -> i64 {
    timestamp.seconds * 1000 + i64::from(timestamp.nanos) / 1_000_000
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn milliseconds_round_trip_before_and_after_the_epoch() {
        for ms in [0, 1, 999, 1000, 1_781_000_000_123, -1, -1001] {
            let t = timestamp(ms);
            assert!((0..1_000_000_000).contains(&t.nanos), "{t:?}");
            assert_eq!(millis(&t), ms);
        }
    }
}
