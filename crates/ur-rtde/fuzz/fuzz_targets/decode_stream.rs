//! Arbitrary bytes as an RTDE stream in either direction: decoding never panics,
//! consumes what it reports, and whatever decodes re-encodes to bytes that decode
//! to the same package.

#![no_main]

use libfuzzer_sys::fuzz_target;
use ur_rtde::{decode, encode, Direction};

fuzz_target!(|data: &[u8]| {
    for direction in [Direction::FromController, Direction::ToController] {
        let mut rest = data;
        // Packages one after another, until an error or an incomplete tail.
        while let Ok(Some((package, used))) = decode(direction, rest) {
            assert!(used > 0 && used <= rest.len(), "used {used} of {}", rest.len());
            if let Ok(bytes) = encode(&package) {
                let (again, n) = decode(direction, &bytes).expect("re-encoded package decodes").expect("complete");
                assert_eq!(n, bytes.len());
                // Bytes, not packages, are compared: NaN doubles are not equal to themselves.
                assert_eq!(encode(&again).expect("encodes again"), bytes);
            }
            rest = &rest[used..];
        }
    }
});
