use super::*;
use proptest::prelude::*;

fn frame(m: Message) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    let n = m.encode(&mut out);
    out[..n].to_vec()
}

#[test]
fn crc_check_value() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
}

/// The vectors of docs/rig-protocol.md (computed there by an independent Python CRC).
#[test]
fn vectors() {
    assert_eq!(
        frame(Message::SetVoltage { seq: 1, mv: 1500 }),
        [
            0xA5, 0x5A, 0x02, 0x01, 0x04, 0x01, 0x00, 0xDC, 0x05, 0xD0, 0x2B
        ]
    );
    assert_eq!(
        frame(Message::Heartbeat { seq: 0x1234 }),
        [0xA5, 0x5A, 0x02, 0x02, 0x02, 0x34, 0x12, 0xA5, 0x2D]
    );
    assert_eq!(
        frame(Message::GetInfo),
        [0xA5, 0x5A, 0x02, 0x03, 0x00, 0xAF, 0xF7]
    );
    assert_eq!(
        frame(Message::ClearFaults { seq: 7, flags: 1 }),
        [0xA5, 0x5A, 0x02, 0x04, 0x03, 0x07, 0x00, 0x01, 0x3B, 0x02]
    );
    let mut out = [0u8; MAX_FRAME];
    let n = Message::Heartbeat { seq: 0x1234 }.encode_version(1, &mut out);
    assert_eq!(
        out[..n],
        [0xA5, 0x5A, 0x01, 0x02, 0x02, 0x34, 0x12, 0x77, 0xC3]
    );
}

#[test]
fn every_payload_has_its_tables_length() {
    for m in [
        Message::SetVoltage { seq: 1, mv: 2 },
        Message::Heartbeat { seq: 1 },
        Message::GetInfo,
        Message::ClearFaults { seq: 1, flags: 0 },
        Message::SetCalibration {
            seq: 1,
            values: CalValues::design(3000),
        },
        Message::Telemetry(Telemetry::default()),
        Message::Info(Info::default()),
        Message::Calibration(Calibration {
            state: CalState::Calibrated,
            values: CalValues::design(3000),
            current_zero_counts: 2048,
            readback_zero_counts: 2047,
        }),
        Message::Error {
            code: ErrorCode::Refused,
            detail: 4,
        },
    ] {
        let f = frame(m);
        assert_eq!(Some(f.len() - 7), payload_len(m.type_code()), "{m:?}");
    }
}

#[test]
fn a_version_1_drive_is_refused_by_name() {
    // A version-1 TELEMETRY (20 bytes) as the v1 firmware sends it.
    let mut f = vec![0xA5, 0x5A, 1, 0x81, 20];
    f.extend([0u8; 20]);
    let crc = crc16(&f[2..]);
    f.extend_from_slice(&crc.to_le_bytes());
    let got: Vec<_> = Decoder::new().feed(&f).collect();
    assert_eq!(got, vec![Err(DecodeError::Version { got: 1 })]);
    let words = DecodeError::Version { got: 1 }.to_string();
    assert!(
        words.contains("version 1") && words.contains("flash firmware/"),
        "{words}"
    );
    assert_eq!(
        DecodeError::Version { got: 3 }.reply(),
        Message::Error {
            code: ErrorCode::Version,
            detail: 3
        }
    );
}

#[test]
fn unknown_type_is_answered() {
    let mut g = vec![0xA5, 0x5A, VERSION, 0x42, 0];
    let crc = crc16(&g[2..]);
    g.extend_from_slice(&crc.to_le_bytes());
    let got: Vec<_> = Decoder::new().feed(&g).collect();
    assert_eq!(got, vec![Err(DecodeError::UnknownType(0x42))]);
}

/// The case proptest found against version 1: a false header announcing 8 bytes before a
/// heartbeat held the heartbeat until 8 more bytes came (at the end of a stream, forever).
/// Version 0 is no version, so the header is refused at once.
#[test]
fn a_false_header_does_not_wait() {
    let mut line = vec![0xA5, 0x5A, 0x00, 0x00, 0x08];
    line.extend(frame(Message::Heartbeat { seq: 9 }));
    let mut d = Decoder::new();
    let got: Vec<_> = d.feed(&line).collect();
    assert_eq!(got, vec![Ok(Message::Heartbeat { seq: 9 })]);
    assert_eq!(d.pending(), 0);
    // A known type with a wrong length is no frame start either.
    let mut line = vec![0xA5, 0x5A, VERSION, 0x01, 0x08];
    line.extend(frame(Message::GetInfo));
    let got: Vec<_> = Decoder::new().feed(&line).collect();
    assert_eq!(got, vec![Ok(Message::GetInfo)]);
}

/// A header that is plausible (telemetry, its length) holds a real frame until the line
/// is idle; the rescan then finds it.
#[test]
fn idle_releases_a_frame_held_by_a_plausible_header() {
    let mut line = vec![0xA5, 0x5A, VERSION, 0x81, 25];
    line.extend(frame(Message::Heartbeat { seq: 5 }));
    let mut d = Decoder::new();
    assert_eq!(d.feed(&line).count(), 0);
    assert_eq!(d.pending(), line.len());
    let got: Vec<_> = d.idle().collect();
    assert_eq!(got, vec![Ok(Message::Heartbeat { seq: 5 })]);
    assert_eq!(d.pending(), 0);
    // And the decoder carries on normally afterwards.
    let got: Vec<_> = d.feed(&frame(Message::GetInfo)).collect();
    assert_eq!(got, vec![Ok(Message::GetInfo)]);
}

#[test]
fn frame_inside_a_rejected_candidate_is_found() {
    // A5 5A with telemetry's header, but only a heartbeat follows: the candidate fails its
    // CRC once enough bytes arrive, and the heartbeat inside it is still decoded.
    let mut line = vec![0xA5, 0x5A, VERSION, 0x81, 25];
    line.extend(frame(Message::Heartbeat { seq: 5 }));
    line.extend([0u8; 25]);
    line.extend(frame(Message::GetInfo));
    let got: Vec<_> = Decoder::new().feed(&line).collect();
    assert_eq!(
        got,
        vec![Ok(Message::Heartbeat { seq: 5 }), Ok(Message::GetInfo)]
    );
}

#[test]
fn calibration_ranges() {
    let d = CalValues::design(3000);
    assert_eq!(d.dac_fs_mv, 2940);
    assert!(d.in_range(3000));
    assert!(
        !CalValues {
            dac_fs_mv: 3300,
            ..d
        }
        .in_range(3000)
    );
    assert!(
        !CalValues {
            dac_offset_mv: -101,
            ..d
        }
        .in_range(3000)
    );
    assert!((d.laser_mm(4095, 4095) - 10.0).abs() < 1e-12);
    assert!((d.laser_mm(0, 4095) + 10.0).abs() < 1e-12);
}

fn any_values() -> impl Strategy<Value = CalValues> {
    (
        any::<u32>(),
        any::<u16>(),
        any::<i16>(),
        any::<u32>(),
        any::<i32>(),
        any::<u32>(),
    )
        .prop_map(|(board_id, fs, off, cs, lmin, lspan)| CalValues {
            board_id,
            dac_fs_mv: fs,
            dac_offset_mv: off,
            current_na_per_count: cs,
            laser_min_um: lmin,
            laser_span_um: lspan,
        })
}

fn any_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (any::<u16>(), any::<i16>()).prop_map(|(seq, mv)| Message::SetVoltage { seq, mv }),
        any::<u16>().prop_map(|seq| Message::Heartbeat { seq }),
        Just(Message::GetInfo),
        (any::<u16>(), any::<u8>()).prop_map(|(seq, flags)| Message::ClearFaults { seq, flags }),
        (any::<u16>(), any_values())
            .prop_map(|(seq, values)| Message::SetCalibration { seq, values }),
        (
            (any::<u16>(), any::<u32>(), any::<u16>(), any::<i16>()),
            (any::<i16>(), any::<i16>(), any::<i32>(), any::<u16>()),
            (any::<u16>(), any::<u16>(), any::<u8>())
        )
            .prop_map(|((seq, t_us, ack, c), (a, m, i, l), (code, f, e))| {
                Message::Telemetry(Telemetry {
                    seq,
                    t_us,
                    ack,
                    commanded_mv: c,
                    applied_mv: a,
                    measured_mv: m,
                    current_ua: i,
                    laser_adc: l,
                    dac_code: code,
                    faults: Faults(f),
                    rx_errors: e,
                })
            }),
        (any::<[u8; 8]>(), any::<[u16; 8]>(), any::<u32>()).prop_map(|(b, w, id)| {
            Message::Info(Info {
                fw_major: b[0],
                fw_minor: b[1],
                board_id: id,
                reset_cause: ResetCause(b[2]),
                cal_state: CalState::from_u8(b[3]),
                rating_mv: w[0],
                hard_limit_mv: w[1],
                watchdog_ms: w[2],
                hw_watchdog_ms: b[4],
                telemetry_hz: w[3],
                dac_bits: b[5],
                adc_bits: b[6],
                laser_full_scale: w[4],
                overcurrent_ma: w[5],
                avcc_mv: w[6],
            })
        }),
        (any::<u8>(), any_values(), any::<u16>(), any::<u16>()).prop_map(|(s, v, z1, z2)| {
            Message::Calibration(Calibration {
                state: CalState::from_u8(s),
                values: CalValues { board_id: 0, ..v },
                current_zero_counts: z1,
                readback_zero_counts: z2,
            })
        }),
        (1u8..5, any::<u8>()).prop_map(|(c, detail)| Message::Error {
            code: ErrorCode::from_u8(c),
            detail
        }),
    ]
}

proptest! {
    // Many cases: these properties guard the link; `PROPTEST_CASES` raises them further
    // (run once with 200 000 before a protocol change lands).
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1024),
        ..ProptestConfig::default()
    })]

    #[test]
    fn round_trip_in_any_chunking(msgs in proptest::collection::vec(any_message(), 1..20),
                                  chunk in 1usize..50) {
        let line: Vec<u8> = msgs.iter().flat_map(|&m| frame(m)).collect();
        let mut d = Decoder::new();
        let mut got = Vec::new();
        for piece in line.chunks(chunk) {
            got.extend(d.feed(piece));
        }
        prop_assert_eq!(got, msgs.iter().map(|&m| Ok(m)).collect::<Vec<_>>());
        prop_assert_eq!(d.stats().garbage_bytes, 0);
        prop_assert_eq!(d.pending(), 0);
    }

    /// Garbage between frames costs no frame after it, by the end of the stream (the idle
    /// rescan); garbage may (rarely) decode as an extra frame, never hide one.
    #[test]
    fn resync_after_garbage(msgs in proptest::collection::vec(any_message(), 1..10),
                            junk in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 10),
                            sync_at in proptest::collection::vec(0usize..40, 10)) {
        let mut line = Vec::new();
        for ((m, j), &at) in msgs.iter().zip(&junk).zip(&sync_at) {
            // Put a sync pair into the junk, so that false headers are common.
            let mut j = j.clone();
            if at + 1 < j.len() {
                j[at] = SYNC[0];
                j[at + 1] = SYNC[1];
            }
            line.extend(j);
            line.extend(frame(*m));
        }
        let mut d = Decoder::new();
        let mut got: Vec<_> = d.feed(&line).filter_map(|r| r.ok()).collect();
        got.extend(d.idle().filter_map(|r| r.ok()));
        prop_assert_eq!(d.pending(), 0);
        let mut it = got.iter();
        for m in &msgs {
            prop_assert!(it.any(|g| g == m), "lost {:?}", m);
        }
    }

    /// A corrupted byte in a frame loses that frame at most, never the next one.
    #[test]
    fn corrupted_frame_loses_only_itself(a in any_message(), b in any_message(),
                                         pos in 0usize..39, flip in 1u8..=255) {
        let mut fa = frame(a);
        let pos = pos % fa.len();
        fa[pos] ^= flip;
        let mut line = fa;
        line.extend(frame(b));
        let mut d = Decoder::new();
        let mut got: Vec<_> = d.feed(&line).filter_map(|r| r.ok()).collect();
        got.extend(d.idle().filter_map(|r| r.ok()));
        prop_assert_eq!(got.last(), Some(&b));
        prop_assert!(got.len() <= 2);
        prop_assert!(!got[..got.len() - 1].contains(&a));
    }
}
