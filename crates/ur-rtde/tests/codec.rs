//! Byte-exact vectors from `../shared/reference/ur-interfaces.md` §2.3, round trips,
//! and malformed input: errors with context, never a panic.

use proptest::prelude::*;
use ur_rtde::{decode, encode, CodecError, Direction, FieldType, Package, Recipe, SetupAnswer, Value, WarningLevel};

use Direction::{FromController, ToController};

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace().map(|b| u8::from_str_radix(b, 16).unwrap()).collect()
}

fn one(direction: Direction, bytes: &[u8]) -> Package {
    let (package, used) = decode(direction, bytes).unwrap().expect("complete package");
    assert_eq!(used, bytes.len());
    package
}

/// Encodes, compares with the reference bytes, decodes back.
fn vector(direction: Direction, package: Package, bytes: &str) {
    let bytes = hex(bytes);
    assert_eq!(encode(&package).unwrap(), bytes, "{package:?}");
    assert_eq!(one(direction, &bytes), package);
}

#[test]
fn reference_vectors_of_every_package_type() {
    vector(ToController, Package::RequestProtocolVersion { version: 2 }, "00 05 56 00 02");
    vector(FromController, Package::ProtocolVersionReply { accepted: true }, "00 04 56 01");
    vector(ToController, Package::GetControllerVersion, "00 03 76");
    vector(
        FromController,
        Package::ControllerVersion { major: 5, minor: 15, bugfix: 2, build: 1234 },
        "00 13 76 00 00 00 05 00 00 00 0f 00 00 00 02 00 00 04 d2",
    );
    vector(ToController, Package::Start, "00 03 53");
    vector(FromController, Package::StartReply { accepted: true }, "00 04 53 01");
    vector(ToController, Package::Pause, "00 03 50");
    vector(FromController, Package::PauseReply { accepted: true }, "00 04 50 01");
    vector(
        Direction::ToController,
        Package::TextMessage { message: "hi".into(), source: "pr3".into(), level: WarningLevel::Info },
        "00 0b 4d 02 68 69 03 70 72 33 03",
    );
    // 125 Hz = 0x405f400000000000; 3 + 8 + 39 name bytes = 50 = 0x32.
    let names: Vec<String> = ["timestamp", "actual_TCP_pose", "runtime_state"].map(String::from).to_vec();
    let mut setup = hex("00 32 4f 40 5f 40 00 00 00 00 00");
    setup.extend_from_slice(b"timestamp,actual_TCP_pose,runtime_state");
    assert_eq!(encode(&Package::SetupOutputs { frequency: 125.0, names: names.clone() }).unwrap(), setup);
    // What ur_rtde sends: the same with a trailing comma (0x33 bytes, as in the reference).
    let mut trailing = hex("00 33 4f 40 5f 40 00 00 00 00 00");
    trailing.extend_from_slice(b"timestamp,actual_TCP_pose,runtime_state,");
    assert_eq!(one(ToController, &trailing), Package::SetupOutputs { frequency: 125.0, names: names.clone() });
    vector(ToController, Package::SetupInputs { names: vec!["input_int_register_24".into()] }, &{
        // 3 + 21 name bytes.
        let mut s = String::from("00 18 49");
        for b in b"input_int_register_24" {
            s.push_str(&format!(" {b:02x}"));
        }
        s
    });
    let reply = Package::SetupOutputsReply {
        recipe_id: 1,
        answers: vec![
            SetupAnswer::Type(FieldType::Double),
            SetupAnswer::Type(FieldType::Vector6d),
            SetupAnswer::Type(FieldType::Uint32),
        ],
    };
    let mut bytes = vec![0x00, 0x1a, b'O', 1];
    bytes.extend_from_slice(b"DOUBLE,VECTOR6D,UINT32");
    assert_eq!(encode(&reply).unwrap(), bytes);
    assert_eq!(one(FromController, &bytes), reply);
    // URCL's refusal vectors: recipe 0 with NOT_FOUND / IN_USE in the slots.
    let mut refused = vec![0x00, 0x16, b'O', 0];
    refused.extend_from_slice(b"NOT_FOUND,VECTOR6D");
    assert_eq!(
        one(FromController, &refused),
        Package::SetupOutputsReply {
            recipe_id: 0,
            answers: vec![SetupAnswer::NotFound, SetupAnswer::Type(FieldType::Vector6d)]
        }
    );
    let mut in_use = vec![0x00, 0x11, b'I', 0];
    in_use.extend_from_slice(b"IN_USE,IN_USE");
    assert_eq!(
        one(FromController, &in_use),
        Package::SetupInputsReply { recipe_id: 0, answers: vec![SetupAnswer::InUse, SetupAnswer::InUse] }
    );
}

#[test]
fn data_package_of_the_reference_recipe_is_64_bytes() {
    let names: Vec<String> = ["timestamp", "actual_TCP_pose", "runtime_state"].map(String::from).to_vec();
    let answers = [FieldType::Double, FieldType::Vector6d, FieldType::Uint32].map(SetupAnswer::Type);
    let recipe = Recipe::from_setup(&names, 1, &answers).unwrap();
    let values = [Value::Double(12.5), Value::Vector6d([0.1, -0.2, 0.3, 0.0, 2.5, -1.0]), Value::Uint32(2)];
    let bytes = encode(&recipe.encode(&values).unwrap()).unwrap();
    assert_eq!(bytes.len(), 64);
    assert_eq!(&bytes[..4], &[0x00, 0x40, b'U', 1]);
    assert_eq!(&bytes[4..12], &12.5f64.to_be_bytes());
    assert_eq!(&bytes[60..], &[0, 0, 0, 2]);
    let Package::Data { recipe_id, payload } = one(FromController, &bytes) else { panic!("not a data package") };
    assert_eq!(recipe.decode(recipe_id, &payload).unwrap(), values);
}

#[test]
fn recipe_refusals_name_the_fields() {
    let names: Vec<String> = ["actual_q", "input_int_register_3", "no_such_field"].map(String::from).to_vec();
    let answers = [SetupAnswer::Type(FieldType::Vector6d), SetupAnswer::InUse, SetupAnswer::NotFound];
    let msg = Recipe::from_setup(&names, 0, &answers).unwrap_err().to_string();
    assert!(msg.contains("input_int_register_3 (IN_USE") && msg.contains("no_such_field (NOT_FOUND"), "{msg}");
    assert!(!msg.contains("actual_q"), "{msg}");
    let msg = Recipe::from_setup(&names[..1], 1, &answers).unwrap_err().to_string();
    assert!(msg.contains("1 fields requested but 3 answers"), "{msg}");

    let recipe = Recipe::from_setup(&names[..1], 2, &answers[..1]).unwrap();
    let msg = recipe.encode(&[Value::Double(1.0)]).unwrap_err().to_string();
    assert!(msg.contains("actual_q is VECTOR6D but the value is DOUBLE"), "{msg}");
    let msg = recipe.decode(2, &[0; 47]).unwrap_err().to_string();
    assert!(msg.contains("47 payload bytes") && msg.contains("take 48"), "{msg}");
    let msg = recipe.decode(3, &[0; 48]).unwrap_err().to_string();
    assert!(msg.contains("recipe 3 read as recipe 2"), "{msg}");
}

#[test]
fn incomplete_malformed_and_unknown_packages() {
    // Incomplete: not an error, read more.
    assert_eq!(decode(ToController, &hex("00")).unwrap(), None);
    assert_eq!(decode(ToController, &hex("00 05 56 00")).unwrap(), None);
    // Two packages back to back: the first one only.
    let (p, used) = decode(FromController, &hex("00 04 53 01 00 04 50 01")).unwrap().unwrap();
    assert_eq!((p, used), (Package::StartReply { accepted: true }, 4));

    let err = decode(ToController, &hex("00 02 56")).unwrap_err();
    assert!(matches!(err, CodecError::SizeTooSmall { size: 2, .. }), "{err}");
    let err = decode(ToController, &hex("00 03 58")).unwrap_err().to_string();
    assert!(err.contains("unknown package type 0x58") && err.contains("00 03 58"), "{err}");
    let err = decode(FromController, &hex("00 06 76 00 00 05")).unwrap_err().to_string();
    assert!(err.contains("controller version reply") && err.contains("3 payload bytes, expected 16"), "{err}");
    let err = decode(FromController, &hex("00 07 4d 09 61 62 63")).unwrap_err().to_string();
    assert!(err.contains("message length 9 but 3 bytes follow"), "{err}");
    let err = decode(FromController, &hex("00 08 4f 01 46 4f 4f 21")).unwrap_err().to_string();
    assert!(err.contains("unknown field type \"FOO!\""), "{err}");
    let err = decode(ToController, &hex("00 06 4f 40 5f 40")).unwrap_err().to_string();
    assert!(err.contains("the frequency alone takes 8"), "{err}");
}

#[test]
fn oversized_requests_are_refused_before_sending() {
    let names: Vec<String> = (0..200).map(|i| format!("output_double_register_{i}")).collect();
    let err = encode(&Package::SetupOutputs { frequency: 500.0, names }).unwrap_err().to_string();
    assert!(err.contains("at most 2048"), "{err}");
    let err = encode(&Package::Data { recipe_id: 1, payload: vec![0; 70_000] }).unwrap_err().to_string();
    assert!(err.contains("size field"), "{err}");
    let err = encode(&Package::SetupInputs { names: vec!["a,b".into()] }).unwrap_err().to_string();
    assert!(err.contains("\"a,b\""), "{err}");
}

fn any_value() -> impl Strategy<Value = Value> {
    let f = any::<f64>().prop_filter("NaN breaks equality", |x| !x.is_nan());
    prop_oneof![
        any::<bool>().prop_map(Value::Bool),
        any::<u8>().prop_map(Value::Uint8),
        any::<u32>().prop_map(Value::Uint32),
        any::<u64>().prop_map(Value::Uint64),
        any::<i32>().prop_map(Value::Int32),
        f.clone().prop_map(Value::Double),
        prop::array::uniform3(f.clone()).prop_map(Value::Vector3d),
        prop::array::uniform6(f).prop_map(Value::Vector6d),
        prop::array::uniform6(any::<i32>()).prop_map(Value::Vector6Int32),
        prop::array::uniform6(any::<u32>()).prop_map(Value::Vector6Uint32),
    ]
}

fn any_package() -> impl Strategy<Value = (Direction, Package)> {
    let name = "[a-z_0-9]{1,30}";
    let answer = prop_oneof![
        Just(SetupAnswer::NotFound),
        Just(SetupAnswer::InUse),
        prop::sample::select(FieldType::ALL.to_vec()).prop_map(SetupAnswer::Type)
    ];
    prop_oneof![
        any::<u16>().prop_map(|version| (ToController, Package::RequestProtocolVersion { version })),
        any::<bool>().prop_map(|accepted| (FromController, Package::ProtocolVersionReply { accepted })),
        Just((ToController, Package::GetControllerVersion)),
        any::<[u32; 4]>().prop_map(|[major, minor, bugfix, build]| (
            FromController,
            Package::ControllerVersion { major, minor, bugfix, build }
        )),
        ("[ -~]{0,80}", "[ -~]{0,20}", 0u8..5).prop_map(|(message, source, level)| (
            FromController,
            Package::TextMessage {
                message,
                source,
                level: [
                    WarningLevel::Exception,
                    WarningLevel::Error,
                    WarningLevel::Warning,
                    WarningLevel::Info,
                    WarningLevel::Other(4)
                ][level as usize]
            }
        )),
        (1.0f64..500.0, prop::collection::vec(name, 1..20))
            .prop_map(|(frequency, names)| (ToController, Package::SetupOutputs { frequency, names })),
        prop::collection::vec(name, 1..20).prop_map(|names| (ToController, Package::SetupInputs { names })),
        (any::<u8>(), prop::collection::vec(answer.clone(), 1..20))
            .prop_map(|(recipe_id, answers)| (FromController, Package::SetupOutputsReply { recipe_id, answers })),
        (any::<u8>(), prop::collection::vec(answer, 1..20))
            .prop_map(|(recipe_id, answers)| (FromController, Package::SetupInputsReply { recipe_id, answers })),
        Just((ToController, Package::Start)),
        any::<bool>().prop_map(|accepted| (FromController, Package::StartReply { accepted })),
        Just((ToController, Package::Pause)),
        any::<bool>().prop_map(|accepted| (FromController, Package::PauseReply { accepted })),
    ]
}

proptest! {
    #[test]
    fn decode_inverts_encode((direction, package) in any_package()) {
        let bytes = encode(&package).unwrap();
        prop_assert_eq!(decode(direction, &bytes).unwrap(), Some((package, bytes.len())));
    }

    #[test]
    fn data_packages_round_trip(values in prop::collection::vec(any_value(), 1..30), id in 1u8..=255) {
        let names: Vec<String> = (0..values.len()).map(|i| format!("f{i}")).collect();
        let answers: Vec<SetupAnswer> = values.iter().map(|v| SetupAnswer::Type(v.field_type())).collect();
        let recipe = Recipe::from_setup(&names, id, &answers).unwrap();
        let bytes = encode(&recipe.encode(&values).unwrap()).unwrap();
        prop_assert_eq!(bytes.len(), 4 + recipe.payload_len());
        let (package, _) = decode(Direction::ToController, &bytes).unwrap().unwrap();
        let Package::Data { recipe_id, payload } = package else { panic!("not data") };
        prop_assert_eq!(recipe.decode(recipe_id, &payload).unwrap(), values);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300), to in any::<bool>()) {
        let direction = if to { ToController } else { FromController };
        let _ = decode(direction, &bytes);
    }

    #[test]
    fn truncated_packages_wait_for_more((direction, package) in any_package(), cut in 0usize..100) {
        let bytes = encode(&package).unwrap();
        let cut = cut % bytes.len();
        prop_assert_eq!(decode(direction, &bytes[..cut]).unwrap(), None);
    }
}
