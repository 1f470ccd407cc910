//! The inference thread's queue: batches form from what waits, a full queue
//! refuses at once, a request whose deadline passed in the queue never runs.

mod common;

use pose_service::batcher::{BatchConfig, Batcher};
use pose_service::PoseError;
use pr3_grpc::Deadline;
use pr3_net::Model;
use std::sync::Arc;
use std::time::Duration;

fn frames(toy: &common::Toy, model: &Model) -> Vec<pr3_types::GrayFrame> {
    toy.test_images().iter().map(|p| model.network.frame(&image::open(p).unwrap())).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_is_batched_and_beyond_the_queue_refused_at_once() {
    let toy = common::toy(2);
    let model = Model::load(&toy.model, tch::Device::Cpu).unwrap();
    let frames = frames(&toy, &model);
    let alone: Vec<_> = frames.iter().map(|f| model.network.poses(&[f]).unwrap()[0]).collect();
    let config = BatchConfig { max_batch: 8, max_delay: Duration::from_millis(20), queue_capacity: 16 };
    let batcher = Arc::new(Batcher::start("toy@1".into(), model.network, config).unwrap());

    // 200 requests at once: the first 16 or so wait, the rest are refused without waiting.
    let calls: Vec<_> = (0..200)
        .map(|i| {
            let (batcher, frame) = (Arc::clone(&batcher), frames[i % frames.len()].clone());
            tokio::spawn(async move { (i, batcher.infer(frame, None, None).await) })
        })
        .collect();
    let (mut answered, mut refused, mut largest_batch) = (0, 0, 0);
    for call in calls {
        let (i, result) = call.await.unwrap();
        match result {
            Ok(answer) => {
                answered += 1;
                largest_batch = largest_batch.max(answer.batch_size);
                // Batched or alone, the same network pose (to well under a pixel).
                let expected = alone[i % alone.len()];
                assert!((answer.pose.u - expected.u).abs() < 1e-3 && (answer.pose.v - expected.v).abs() < 1e-3);
            }
            Err(PoseError::QueueFull { capacity, .. }) => {
                assert_eq!(capacity, 16);
                refused += 1;
            }
            Err(other) => panic!("unexpected {other}"),
        }
    }
    assert!(answered >= 16, "{answered} answered");
    assert!(refused > 0, "a flood of 200 over a queue of 16 refuses some");
    assert!(largest_batch > 1 && largest_batch <= 8, "batches of up to 8 form: {largest_batch}");
    let status = tonic::Status::from(PoseError::QueueFull { model: "toy@1".into(), capacity: 16 });
    assert_eq!(status.code(), tonic::Code::ResourceExhausted);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_whose_deadline_passed_in_the_queue_is_dropped() {
    let toy = common::toy(1);
    let model = Model::load(&toy.model, tch::Device::Cpu).unwrap();
    let frame = frames(&toy, &model).remove(0);
    let batcher = Batcher::start("toy@1".into(), model.network, BatchConfig::default()).unwrap();
    let passed = Deadline(tokio::time::Instant::now() - Duration::from_millis(1));
    let error = batcher.infer(frame.clone(), None, Some(passed)).await.unwrap_err();
    assert!(matches!(error, PoseError::DeadlineInQueue { .. }), "{error}");
    assert_eq!(tonic::Status::from(error).code(), tonic::Code::DeadlineExceeded);
    let later = Deadline(tokio::time::Instant::now() + Duration::from_secs(10));
    assert!(batcher.infer(frame, None, Some(later)).await.is_ok());
}
