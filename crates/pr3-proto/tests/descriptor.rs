//! The descriptor set that server reflection serves holds exactly the API's
//! services; a renamed or lost service would break every grpcurl script.

use prost::Message;

#[test]
fn the_descriptor_set_pins_the_services_of_the_api() {
    let set = prost_types::FileDescriptorSet::decode(pr3_proto::v1::FILE_DESCRIPTOR_SET).unwrap();
    let mut services: Vec<String> = set
        .file
        .iter()
        .filter(|f| f.package() == "pr3.v1")
        .flat_map(|f| f.service.iter().map(|s| format!("pr3.v1.{}", s.name())))
        .collect();
    services.sort();
    assert_eq!(
        services,
        [
            "pr3.v1.CameraService",
            "pr3.v1.ModelRegistry",
            "pr3.v1.MotionOrchestrator",
            "pr3.v1.PoseService",
            "pr3.v1.SimulatorService",
            "pr3.v1.TeachStore",
            "pr3.v1.TrainingService"
        ]
    );
    // Every enum starts with its _UNSPECIFIED zero value (buf's STANDARD rule).
    for file in set.file.iter().filter(|f| f.package() == "pr3.v1") {
        for e in &file.enum_type {
            let zero = e.value.iter().find(|v| v.number() == 0).map(|v| v.name().to_owned());
            assert!(zero.is_some_and(|z| z.ends_with("_UNSPECIFIED")), "{} in {}", e.name(), file.name());
        }
    }
}
