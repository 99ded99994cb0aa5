//! Malformed input: every case is an error naming the line and what was expected.
#![allow(missing_docs, reason = "integration tests are not API")]

use std::fmt::Write as _;

use duet_core::bvh::parse;

const GOOD: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 90 0 0 0 0 0 0 0
0 91 0 0 0 0 0 0 0
";

fn err(src: &str) -> duet_core::BvhError {
    parse(src.as_bytes(), "bad.bvh").expect_err("should fail")
}

fn check(src: &str, line: usize, needle: &str) {
    let e = err(src);
    assert_eq!(e.source_name, "bad.bvh");
    assert_eq!(e.line, line, "line of: {e}");
    assert!(
        e.message.contains(needle),
        "message {:?} should contain {needle:?}",
        e.message
    );
    assert!(
        e.to_string().starts_with(&format!("bad.bvh:{line}: ")),
        "{e}"
    );
}

#[test]
fn good_fixture_parses() {
    assert_eq!(parse(GOOD.as_bytes(), "good").unwrap().num_frames(), 2);
}

#[test]
fn truncated_motion() {
    let cut = &GOOD[..GOOD.len() - 10];
    check(cut, 20, "unexpected end of file: expected 18 values");
}

#[test]
fn truncated_hierarchy() {
    check(
        &GOOD[..GOOD.find("Spine").unwrap() + 5],
        6,
        "expected '{' to open joint 'Spine'",
    );
    check(
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0",
        4,
        "unexpected end of file: expected OFFSET of joint 'Hips'",
    );
}

#[test]
fn wrong_value_count() {
    check(
        &GOOD.replace("0 91 0 0 0 0 0 0 0\n", "0 91 0 0 0 0 0 0 0 5\n"),
        20,
        "more values than 2 frames x 9 channels",
    );
    check(
        &GOOD.replace("Frames: 2", "Frames: 3"),
        20,
        "expected 27 values (3 frames x 9 channels), found 18",
    );
}

#[test]
fn non_numbers() {
    check(
        &GOOD.replace("0 91 0 0", "0 91 zero 0"),
        20,
        "expected a number for channel 'Hips Zposition' of frame 2",
    );
    check(
        &GOOD.replace(
            "OFFSET 0 10 0\n    CHANNELS",
            "OFFSET 0 1x0 0\n    CHANNELS",
        ),
        8,
        "expected a number for OFFSET of joint 'Spine'",
    );
    check(
        &GOOD.replace("Frame Time: 0.01", "Frame Time: fast"),
        18,
        "expected a number for 'Frame Time:'",
    );
    check(
        &GOOD.replace("Frames: 2", "Frames: two"),
        17,
        "non-negative integer",
    );
    check(
        &GOOD.replace("CHANNELS 3", "CHANNELS three"),
        9,
        "channel count of joint 'Spine'",
    );
}

#[test]
fn nan_and_infinity() {
    check(
        &GOOD.replace("0 91 0 0", "0 NaN 0 0"),
        20,
        "expected a finite number for channel 'Hips Yposition'",
    );
    check(&GOOD.replace("0 91 0 0", "0 inf 0 0"), 20, "finite number");
    check(
        &GOOD.replace("0 91 0 0", "0 -infinity 0 0"),
        20,
        "finite number",
    );
    check(
        &GOOD.replace(
            "OFFSET 0 10 0\n    CHANNELS",
            "OFFSET 0 nan 0\n    CHANNELS",
        ),
        8,
        "finite number for OFFSET",
    );
    check(
        &GOOD.replace("Frame Time: 0.01", "Frame Time: 0"),
        18,
        "is outside 0.0005 to 1 s",
    );
}

#[test]
fn unknown_keywords_and_channels() {
    check(
        &GOOD.replace(
            "CHANNELS 3 Zrotation",
            "SCALE 1 1 1\n    CHANNELS 3 Zrotation",
        ),
        9,
        "unknown keyword 'SCALE' in joint 'Spine'",
    );
    check(
        &GOOD.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"),
        9,
        "expected a channel name",
    );
    check(
        &GOOD.replace(
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Zrotation Xrotation Zrotation",
        ),
        9,
        "appears twice",
    );
    check(
        &GOOD.replace("CHANNELS 3", "CHANNELS 7"),
        9,
        "expected 0 to 6",
    );
    check(
        &GOOD.replace("HIERARCHY", "HIERARCHIE"),
        1,
        "expected 'HIERARCHY'",
    );
    check(
        &GOOD.replace("MOTION", "MOTOIN"),
        16,
        "expected 'ROOT' or 'MOTION'",
    );
    check(
        &GOOD.replace("End Site", "End Sight"),
        10,
        "expected 'Site'",
    );
}

#[test]
fn unbalanced_braces() {
    // A missing '}' makes MOTION look like a keyword inside the root.
    check(
        &GOOD.replacen("  }\n}\n", "  }\n", 1),
        15,
        "unknown keyword 'MOTION' in joint 'Hips'",
    );
    check(
        &GOOD.replacen("}\nMOTION", "}\n}\nMOTION", 1),
        16,
        "expected 'ROOT' or 'MOTION', found '}'",
    );
    check(
        &GOOD.replacen("  {\n    OFFSET 0 10", "    OFFSET 0 10", 1),
        7,
        "expected '{' to open joint 'Spine'",
    );
    check(
        "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 0\n",
        6,
        "expected '}' to close joint 'Hips'",
    );
}

#[test]
fn missing_pieces() {
    check(
        &GOOD.replacen("  OFFSET 0 0 0\n", "", 1),
        14,
        "joint 'Hips' has no OFFSET",
    );
    check(
        "HIERARCHY\nROOT\n{\n",
        2,
        "expected a joint name after 'ROOT'",
    );
    check(
        "HIERARCHY\nMOTION\nFrames: 0\n",
        2,
        "hierarchy has no joints",
    );
    check(
        &GOOD[..GOOD.find("Frames").unwrap()],
        17,
        "expected 'Frames:'",
    );
}

#[test]
fn empty_and_binary() {
    check("", 1, "empty file");
    check("  \n\t\r\n", 3, "empty file");
    check(
        "\u{89}PNG\r\n\u{1a}\n\0\0\0\rIHDR",
        1,
        "expected 'HIERARCHY' at the start of a BVH file",
    );
    let bin: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
        .collect();
    assert!(parse(&bin, "bin").is_err());
}

#[test]
fn deep_nesting_does_not_overflow_the_stack() {
    let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
    for j in 0..200_000 {
        let _ = write!(s, "JOINT j{j}\n{{\nOFFSET 0 1 0\n");
    }
    let e = parse(s.as_bytes(), "deep").unwrap_err();
    assert!(e.message.contains("unexpected end of file"), "{e}");
}

#[test]
fn hostile_frame_count_does_not_allocate_it() {
    let src = GOOD.replace("Frames: 2", "Frames: 900000000000000");
    let e = err(&src);
    assert!(
        e.message.contains("unexpected end of file") || e.message.contains("too many"),
        "{e}"
    );
}

#[test]
fn joint_names_must_be_unique_printable_text() {
    check(
        &GOOD.replace("JOINT Spine", "JOINT Hips"),
        6,
        "a second joint named 'Hips'",
    );
    check(
        &GOOD.replace("JOINT Spine", "JOINT Spi\0ne"),
        6,
        "holds a control character",
    );
    let mut bytes = GOOD.replace("JOINT Spine", "JOINT Spi@ne").into_bytes();
    let at = bytes.iter().position(|&b| b == b'@').unwrap();
    bytes[at] = 0xFF;
    let e = parse(&bytes, "bad.bvh").expect_err("invalid UTF-8 must fail");
    assert_eq!(e.line, 6, "{e}");
    assert!(e.message.contains("is not UTF-8 text"), "{e}");
    // A space inside a name is text some exporters write: it stays.
    let spaced = GOOD.replace("JOINT Spine", "JOINT Lower Spine");
    let m = parse(spaced.as_bytes(), "ok").unwrap();
    assert_eq!(m.skeleton.joints[1].name, "Lower Spine");
}

#[test]
fn frame_times_outside_the_range_are_refused_before_allocating() {
    for (ft, needle) in [
        ("1e-9", "is outside"),
        ("1e300", "is outside"),
        ("0", "is outside"),
        ("-0.01", "is outside"),
    ] {
        check(
            &GOOD.replace("Frame Time: 0.01", &format!("Frame Time: {ft}")),
            18,
            needle,
        );
    }
}
