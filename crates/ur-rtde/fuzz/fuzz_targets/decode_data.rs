//! Arbitrary data-package payloads under arbitrary recipes: the first byte gives
//! the number of fields, the next ones their types, the rest is the payload.
//! Decoding never panics, and decoding is stable: a decoded payload encodes to
//! bytes that decode to the same values. (Not always to the input bytes: a bool
//! byte other than 0 reads as true, as on the controller, and encodes as 1.)

#![no_main]

use libfuzzer_sys::fuzz_target;
use ur_rtde::{FieldType, Package, Recipe};

fuzz_target!(|data: &[u8]| {
    let Some((&n, rest)) = data.split_first() else { return };
    let n = usize::from(n % 32).min(rest.len());
    let (types, payload) = rest.split_at(n);
    let fields = types
        .iter()
        .enumerate()
        .map(|(i, t)| (format!("field_{i}"), FieldType::ALL[usize::from(*t) % FieldType::ALL.len()]))
        .collect();
    let recipe = Recipe { id: 1, fields };
    let encoded = |values: &[ur_rtde::Value]| match recipe.encode(values).expect("decoded values fit their recipe") {
        Package::Data { payload, .. } => payload,
        other => panic!("a recipe encoded {other:?}"),
    };
    if let Ok(values) = recipe.decode(1, payload) {
        let once = encoded(&values);
        assert_eq!(once.len(), payload.len());
        let again = recipe.decode(1, &once).expect("re-encoded payload decodes");
        // Bytes, not values, are compared: NaN doubles are not equal to themselves.
        assert_eq!(encoded(&again), once);
    }
});
