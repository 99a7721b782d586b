//! Event files written and read back: framing, CRCs, tags, steps and values.

use tblog::{EventWhat, EventWriter, crc32c, read_events, read_scalars};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tblog-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn crc32c_check_value() {
    // the standard check value of CRC-32C (RFC 3720 appendix B.4)
    assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
}

#[test]
fn masked_crc_is_tfrecords() {
    // TFRecord's mask: rotate right by 15, add 0xa282ead8
    assert_eq!(tblog::masked_crc32c(b""), 0xa282_ead8);
    // crc 0xE3069283 rotated right by 15 is 0x2507_C60D; plus the mask constant
    assert_eq!(tblog::masked_crc32c(b"123456789"), 0xC78A_B0E5);
}

#[test]
fn scalars_read_back() {
    let d = tmp("scalars");
    let mut w = EventWriter::create(&d).unwrap();
    w.scalars(0, &[("a/x", 1.5), ("a/y", -2.0)]).unwrap();
    w.scalars(2048, &[("a/x", 0.25)]).unwrap();
    let path = w.path().to_path_buf();
    drop(w);
    let ev = read_events(&path).unwrap();
    assert_eq!(ev.len(), 3);
    assert_eq!(ev[0].what, EventWhat::FileVersion("brain.Event:2".into()));
    assert_eq!(ev[2].step, 2048);
    assert_eq!(
        read_scalars(&d).unwrap(),
        vec![
            ("a/x".to_string(), 0, 1.5),
            ("a/y".to_string(), 0, -2.0),
            ("a/x".to_string(), 2048, 0.25)
        ]
    );
}

#[test]
fn session_start_drops_later_steps() {
    let d = tmp("session");
    let mut w = EventWriter::create(&d).unwrap();
    for s in [10, 20, 30] {
        w.scalars(s, &[("t", s as f64)]).unwrap();
    }
    drop(w);
    let mut w = EventWriter::create(&d).unwrap();
    w.session_start(21).unwrap();
    w.scalars(25, &[("t", 25.0)]).unwrap();
    drop(w);
    let got: Vec<i64> = read_scalars(&d).unwrap().iter().map(|p| p.1).collect();
    assert_eq!(got, vec![10, 20, 25]);
}

#[test]
fn corrupt_file_is_an_error_naming_it() {
    let d = tmp("corrupt");
    let mut w = EventWriter::create(&d).unwrap();
    w.scalars(1, &[("t", 1.0)]).unwrap();
    let path = w.path().to_path_buf();
    drop(w);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 6;
    bytes[last] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let e = read_events(&path).unwrap_err().to_string();
    assert!(e.contains("tfevents") && e.contains("crc mismatch"), "{e}");
}
