//! Samples made on worker threads while the consumer (the training loop) works.

use crate::{Synthesizer, SyntheticSample};
use std::collections::BTreeMap;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

/// An ordered stream of samples `first..first + count`, made by `workers` threads
/// that stay at most `lookahead` samples ahead of the consumer. Sample order (and
/// so training) is the same for any number of workers.
pub struct SampleStream {
    receiver: Receiver<(u64, SyntheticSample)>,
    pending: BTreeMap<u64, SyntheticSample>,
    next: u64,
    end: u64,
    workers: Vec<JoinHandle<()>>,
}

impl SampleStream {
    /// Starts the workers.
    pub fn start(synth: Arc<Synthesizer>, first: u64, count: u64, workers: usize, lookahead: usize) -> Self {
        let workers = workers.max(1);
        let (sender, receiver) = sync_channel(lookahead.max(workers));
        let handles = (0..workers as u64)
            .map(|w| {
                let synth = Arc::clone(&synth);
                let sender = sender.clone();
                std::thread::spawn(move || {
                    let mut index = first + w;
                    while index < first + count {
                        // A closed channel means the consumer is gone: stop quietly.
                        if sender.send((index, synth.sample(index))).is_err() {
                            return;
                        }
                        index += workers as u64;
                    }
                })
            })
            .collect();
        Self { receiver, pending: BTreeMap::new(), next: first, end: first + count, workers: handles }
    }
}

impl Iterator for SampleStream {
    type Item = SyntheticSample;

    fn next(&mut self) -> Option<SyntheticSample> {
        if self.next >= self.end {
            return None;
        }
        while !self.pending.contains_key(&self.next) {
            match self.receiver.recv() {
                Ok((i, s)) => {
                    self.pending.insert(i, s);
                }
                // All workers ended without producing `next`: a worker panicked.
                Err(_) => panic!("synthesis worker ended early at sample {}", self.next),
            }
        }
        let sample = self.pending.remove(&self.next);
        self.next += 1;
        sample
    }
}

impl Drop for SampleStream {
    fn drop(&mut self) {
        // Unblock workers waiting on a full channel, then join them.
        let (_, dummy) = sync_channel(0);
        drop(std::mem::replace(&mut self.receiver, dummy));
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}
