//! Determinism is a contract: the same world and seed give a byte-identical bag; another seed
//! gives another bag.

mod common;

use sha2::{Digest, Sha256};

fn digest(path: &std::path::Path) -> String {
    let bytes = std::fs::read(path).expect("bag readable");
    format!("{:x}", Sha256::digest(&bytes))
}

#[test]
fn same_seed_gives_byte_identical_bag_and_another_seed_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let world = common::tiny_world(None);
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    let c = dir.path().join("c.mcap");
    let ra = common::simulate(&world, &a, 1);
    let rb = common::simulate(&common::tiny_world(None), &b, 1);
    assert_eq!(ra.messages, rb.messages);
    assert_eq!(
        digest(&a),
        digest(&b),
        "same world + seed must give the same bytes"
    );
    common::simulate(&common::tiny_world(Some(12)), &c, 1);
    assert_ne!(digest(&a), digest(&c), "another seed must give another bag");
}
