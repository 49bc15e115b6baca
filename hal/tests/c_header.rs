//! include/rtcd_wire.h, the C view of the wire types, is generated and checked here:
//! - cbindgen reads src/wire.rs (settings: cbindgen.toml) for the structs and the constants;
//! - the compiled Rust types give what cbindgen cannot read from the source: the iceoryx2 type
//!   names of `#[type_name(...)]`, the services' quality of service (src/services.rs), and the
//!   size, the alignment and every field's offset, written into the header as static assertions;
//! - the checked-in header must be exactly what this generates (`RTCD_BLESS=1` writes it);
//! - gcc compiles the header as C11 and g++ as C++17 with every warning an error, and a C program
//!   built on it prints each field's offset and size, which must be Rust's.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use iceoryx2::prelude::ZeroCopySend;
use rtcd_hal::services::{
    Channel, Plant, EVENT_MAX_LISTENERS, EVENT_MAX_NOTIFIERS, HISTORY_SIZE, MAX_NODES,
    SAFE_OVERFLOW,
};
use rtcd_hal::wire::{
    ActuatorCommand, ActuatorReport, ConveyorSensors, Header, SonarDetection, SonarDetections,
    SonarFrame, SrmsSensors,
};

const BLESS: &str = "RTCD_BLESS=1 cargo test -p rtcd-hal --test c_header";

struct Field {
    name: &'static str,
    offset: usize,
    size: usize,
}

/// One wire type as Rust compiled it.
struct Layout {
    rust: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

impl Layout {
    fn c_name(&self) -> String {
        format!("rtcd_{}", self.rust)
    }
}

fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize {
    core::mem::size_of::<F>()
}

/// The layout of a wire type; every field must be named (the test checks the list against the
/// struct cbindgen generated).
macro_rules! layout {
    ($t:ident { $($f:ident),* $(,)? }) => {
        Layout {
            rust: stringify!($t),
            // SAFETY: type_name only returns the string given to the derive.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: core::mem::size_of::<$t>(),
            align: core::mem::align_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($f),
                offset: core::mem::offset_of!($t, $f),
                size: size_of_field(|x: &$t| &x.$f),
            }),*],
        }
    };
}

fn layouts() -> Vec<Layout> {
    vec![
        layout!(Header { seq, stamp_ns }),
        layout!(ConveyorSensors {
            header,
            belt_counts,
            table_counts,
            rel_e_m,
            rel_flags,
            workpiece_count,
            applied_report_seq,
        }),
        layout!(SrmsSensors {
            header,
            theta_rad,
            theta_dot_rad_s,
            ee_pose_m_rad,
            ee_rate_m_s_rad_s,
            elastic_m_rad,
            applied_report_seq,
        }),
        layout!(ActuatorCommand {
            header,
            mode,
            arm_epoch,
            n_channels,
            _pad,
            values,
            sensor_seq,
            sensor_stamp_ns,
            cycle_deadline_ns,
            cycle_wake_ns,
        }),
        layout!(ActuatorReport {
            header,
            state,
            arm_epoch,
            n_channels,
            _pad,
            applied,
            cmd_seq,
            cmd_stamp_ns,
            sensor_stamp_ns,
            commands_received,
            command_gaps,
            commands_refused,
            clamps,
            latches,
        }),
        layout!(SonarFrame {
            header,
            ping,
            channels,
            samples_per_channel,
            air_temperature_c,
            samples,
        }),
        layout!(SonarDetection {
            range_m,
            bearing_rad,
            strength,
            snr_db,
            bearing_std_rad,
        }),
        layout!(SonarDetections {
            header,
            ping,
            frame_stamp_ns,
            n,
            overflowed,
            items,
        }),
    ]
}

fn hal_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn header_path() -> PathBuf {
    hal_dir().join("include/rtcd_wire.h")
}

/// `RTCD_TYPE_NAME_ACTUATOR_COMMAND` for `ActuatorCommand`.
fn macro_case(rust: &str) -> String {
    let mut out = String::new();
    for (i, c) in rust.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

/// What cbindgen cannot read from the source, from the compiled types and src/services.rs.
fn trailer(layouts: &[Layout]) -> String {
    let mut t = String::new();
    let w = &mut t;
    let _ = writeln!(
        w,
        "/* The iceoryx2 type name of each message: a publish-subscribe service"
    );
    let _ = writeln!(
        w,
        " * connects only ports that agree on it, on the size and on the alignment. */"
    );
    for l in layouts {
        let _ = writeln!(
            w,
            "#define RTCD_TYPE_NAME_{} \"{}\"",
            macro_case(l.rust),
            l.type_name
        );
    }
    let _ = writeln!(w);
    let _ = writeln!(
        w,
        "/* Service names: RTCD_SERVICE_NAME_FORMAT with the instance, a plant and a channel, e.g."
    );
    let _ = writeln!(
        w,
        " * \"{}\". Each publish-subscribe service has an event service",
        rtcd_hal::services::service_name("main", Plant::Conveyor, Channel::Commands)
    );
    let _ = writeln!(
        w,
        " * of the same name: a publisher notifies it after every send, a subscriber waits on it. */"
    );
    let _ = writeln!(w, "#define RTCD_SERVICE_NAME_FORMAT \"rtcd/%s/%s/%s\"");
    for p in [Plant::Conveyor, Plant::Srms, Plant::Sonar] {
        let _ = writeln!(
            w,
            "#define RTCD_PLANT_{} \"{}\"",
            p.as_str().to_ascii_uppercase(),
            p.as_str()
        );
    }
    let channels = [
        Channel::Sensors,
        Channel::Commands,
        Channel::Reports,
        Channel::Frames,
        Channel::Detections,
    ];
    for c in channels {
        let _ = writeln!(
            w,
            "#define RTCD_CHANNEL_{} \"{}\"",
            c.as_str().to_ascii_uppercase(),
            c.as_str()
        );
    }
    let _ = writeln!(w);
    let _ = writeln!(
        w,
        "/* Node names: RTCD_NODE_NAME_FORMAT with the instance and the process's role, e.g."
    );
    let _ = writeln!(
        w,
        " * \"{}\". */",
        rtcd_hal::services::node_name("main", "actuator-conveyor")
    );
    let _ = writeln!(w, "#define RTCD_NODE_NAME_FORMAT \"rtcd.%s.%s\"");
    let _ = writeln!(w);
    let _ = writeln!(
        w,
        "/* The quality of service every process opens each service with: the first process fixes"
    );
    let _ = writeln!(
        w,
        " * it for all, and a process that asks for more than that is refused. */"
    );
    // One value for every channel but the sonar's frames: written once, checked for each.
    let buffer_of = |c: Channel| c.subscriber_buffer();
    let common = channels
        .iter()
        .filter(|c| **c != Channel::Frames)
        .map(|c| (c.max_publishers(), c.max_subscribers(), buffer_of(*c)))
        .collect::<std::collections::BTreeSet<_>>();
    assert_eq!(
        common.len(),
        1,
        "the channels other than frames no longer share one quality of service: give each its own defines"
    );
    let (publishers, subscribers, buffer) = *common.first().unwrap();
    assert_eq!(
        (
            Channel::Frames.max_publishers(),
            Channel::Frames.max_subscribers()
        ),
        (publishers, subscribers),
        "frames' publishers and subscribers differ from the other channels': give them their own defines"
    );
    let _ = writeln!(w, "#define RTCD_QOS_MAX_PUBLISHERS {publishers}");
    let _ = writeln!(w, "#define RTCD_QOS_MAX_SUBSCRIBERS {subscribers}");
    let _ = writeln!(w, "#define RTCD_QOS_SUBSCRIBER_MAX_BUFFER_SIZE {buffer}");
    let _ = writeln!(
        w,
        "#define RTCD_QOS_SUBSCRIBER_MAX_BUFFER_SIZE_FRAMES {}",
        buffer_of(Channel::Frames)
    );
    let _ = writeln!(w, "#define RTCD_QOS_HISTORY_SIZE {HISTORY_SIZE}");
    let _ = writeln!(
        w,
        "#define RTCD_QOS_ENABLE_SAFE_OVERFLOW {}",
        u8::from(SAFE_OVERFLOW)
    );
    let _ = writeln!(w, "#define RTCD_QOS_MAX_NODES {MAX_NODES}");
    let _ = writeln!(
        w,
        "#define RTCD_QOS_EVENT_MAX_NOTIFIERS {EVENT_MAX_NOTIFIERS}"
    );
    let _ = writeln!(
        w,
        "#define RTCD_QOS_EVENT_MAX_LISTENERS {EVENT_MAX_LISTENERS}"
    );
    let _ = writeln!(w);
    let _ = writeln!(
        w,
        "/* The layout of each message, as the Rust compiler laid it out. */"
    );
    let _ = writeln!(w, "#ifdef __cplusplus");
    let _ = writeln!(w, "#define RTCD_STATIC_ASSERT(c, m) static_assert(c, m)");
    let _ = writeln!(w, "#define RTCD_ALIGNOF(t) alignof(t)");
    let _ = writeln!(w, "#else");
    let _ = writeln!(w, "#define RTCD_STATIC_ASSERT(c, m) _Static_assert(c, m)");
    let _ = writeln!(w, "#define RTCD_ALIGNOF(t) _Alignof(t)");
    let _ = writeln!(w, "#endif");
    for l in layouts {
        let c = l.c_name();
        let _ = writeln!(w);
        let _ = writeln!(
            w,
            "RTCD_STATIC_ASSERT(sizeof({c}) == {}, \"{c} is {} bytes\");",
            l.size, l.size
        );
        let _ = writeln!(
            w,
            "RTCD_STATIC_ASSERT(RTCD_ALIGNOF({c}) == {}, \"{c} is aligned to {} bytes\");",
            l.align, l.align
        );
        for f in &l.fields {
            let _ = writeln!(
                w,
                "RTCD_STATIC_ASSERT(offsetof({c}, {}) == {}, \"{c}.{} at byte {}\");",
                f.name, f.offset, f.name, f.offset
            );
        }
    }
    t
}

/// The header as it must be: cbindgen's structs and constants, then [`trailer`].
fn generate() -> String {
    let layouts = layouts();
    let mut config =
        cbindgen::Config::from_file(hal_dir().join("cbindgen.toml")).expect("hal/cbindgen.toml");
    config.trailer = Some(trailer(&layouts));
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(hal_dir().join("src/wire.rs"))
        .generate()
        .expect("cbindgen on hal/src/wire.rs");
    let mut out = Vec::new();
    bindings.write(&mut out);
    let text = String::from_utf8(out).expect("cbindgen writes UTF-8");
    check_fields_are_complete(&text, &layouts);
    text
}

/// The fields of each `typedef struct rtcd_X { ... } rtcd_X;` cbindgen wrote, by struct name.
fn c_struct_fields(text: &str) -> Vec<(String, Vec<String>)> {
    let mut out = Vec::new();
    let mut current: Option<Vec<String>> = None;
    for line in text.lines() {
        let l = line.trim();
        if l.starts_with("typedef struct ") && l.ends_with('{') {
            current = Some(Vec::new());
        } else if let Some(fields) = current.as_mut() {
            if let Some(name) = l.strip_prefix("} ").and_then(|r| r.strip_suffix(';')) {
                out.push((name.to_string(), current.take().unwrap()));
            } else if let Some(decl) = l.strip_suffix(';') {
                let decl = decl.split('[').next().unwrap();
                fields.push(decl.rsplit(' ').next().unwrap().to_string());
            }
        }
    }
    out
}

/// Every struct cbindgen wrote has a [`layout!`] here naming the same fields, in order.
fn check_fields_are_complete(text: &str, layouts: &[Layout]) {
    let structs = c_struct_fields(text);
    for (name, fields) in &structs {
        let l = layouts
            .iter()
            .find(|l| &l.c_name() == name)
            .unwrap_or_else(|| {
                panic!("{name}: a new wire type: add its layout!() to hal/tests/c_header.rs")
            });
        let listed: Vec<&str> = l.fields.iter().map(|f| f.name).collect();
        assert_eq!(
            fields.iter().map(String::as_str).collect::<Vec<_>>(),
            listed,
            "{name}: the fields in src/wire.rs differ from its layout!() in hal/tests/c_header.rs"
        );
    }
    assert_eq!(
        structs.len(),
        layouts.len(),
        "a layout!() in hal/tests/c_header.rs names a type cbindgen did not write"
    );
}

#[test]
fn the_checked_in_c_header_is_the_one_the_wire_types_generate() {
    let want = generate();
    let path = header_path();
    if std::env::var_os("RTCD_BLESS").is_some_and(|v| v == "1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &want).unwrap();
        println!("wrote {}", path.display());
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        let line = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        panic!(
            "{} is not what hal/src/wire.rs generates (first difference at line {}:\n  checked in: {:?}\n  generated:  {:?})\nregenerate it with `{BLESS}` and commit it",
            path.display(),
            line + 1,
            have.lines().nth(line).unwrap_or("<end of file>"),
            want.lines().nth(line).unwrap_or("<end of file>"),
        );
    }
}

/// Runs a compiler; None (with a note) if it is not installed.
fn compile(compiler: &str, args: &[&str], dir: &Path) -> Option<std::process::Output> {
    match Command::new(compiler).args(args).current_dir(dir).output() {
        Ok(out) => Some(out),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            println!("skip: {compiler} is not installed, the header is not compiled with it");
            None
        }
        Err(e) => panic!("{compiler}: {e}"),
    }
}

fn assert_compiled(compiler: &str, out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{compiler} refuses hal/include/rtcd_wire.h:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_c_header_compiles_and_gives_rust_s_layout() {
    let include = hal_dir().join("include");
    let include_flag = format!("-I{}", include.display());
    let dir = std::env::temp_dir().join(format!("rtcd-c-header-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let layouts = layouts();

    // A program that prints what the C compiler made of every field.
    let mut c = String::from("#include <stdio.h>\n#include \"rtcd_wire.h\"\n\nint main(void) {\n");
    for l in &layouts {
        let name = l.c_name();
        let _ = writeln!(
            c,
            "    printf(\"{} size %zu align %zu\\n\", sizeof({name}), (size_t)RTCD_ALIGNOF({name}));",
            l.rust
        );
        for f in &l.fields {
            let _ = writeln!(
                c,
                "    printf(\"{}.{} offset %zu size %zu\\n\", offsetof({name}, {}), sizeof((({name} *)0)->{}));",
                l.rust, f.name, f.name, f.name
            );
        }
        let _ = writeln!(
            c,
            "    printf(\"{} type %s\\n\", RTCD_TYPE_NAME_{});",
            l.rust,
            macro_case(l.rust)
        );
    }
    c.push_str("    return 0;\n}\n");
    std::fs::write(dir.join("layout.c"), &c).unwrap();
    std::fs::write(
        dir.join("syntax.cpp"),
        "#include \"rtcd_wire.h\"\nint main() { return 0; }\n",
    )
    .unwrap();

    let strict = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"];
    let mut args = vec!["-std=c11"];
    args.extend(strict);
    args.extend([include_flag.as_str(), "layout.c", "-o", "layout"]);
    let Some(out) = compile("gcc", &args, &dir) else {
        return;
    };
    assert_compiled("gcc", &out);
    let mut args = vec!["-std=c++17", "-fsyntax-only"];
    args.extend(strict);
    args.extend([include_flag.as_str(), "syntax.cpp"]);
    if let Some(out) = compile("g++", &args, &dir) {
        assert_compiled("g++", &out);
    }

    let run = Command::new(dir.join("layout")).output().unwrap();
    assert!(run.status.success());
    let printed = String::from_utf8(run.stdout).unwrap();
    let mut want = String::new();
    for l in &layouts {
        let _ = writeln!(want, "{} size {} align {}", l.rust, l.size, l.align);
        for f in &l.fields {
            let _ = writeln!(
                want,
                "{}.{} offset {} size {}",
                l.rust, f.name, f.offset, f.size
            );
        }
        let _ = writeln!(want, "{} type {}", l.rust, l.type_name);
    }
    let _ = std::fs::remove_dir_all(&dir);
    for (c_line, rust_line) in printed.lines().zip(want.lines()) {
        assert_eq!(c_line, rust_line, "C and Rust disagree (C first)");
    }
    assert_eq!(printed.lines().count(), want.lines().count());
}

#[test]
fn a_header_that_differs_from_rust_fails_to_compile() {
    // The static assertions are what catches a hand-edited or stale header in a C build: one
    // field moved must stop the compiler.
    let text = std::fs::read_to_string(header_path()).expect("hal/include/rtcd_wire.h");
    let moved = text.replacen("uint32_t arm_epoch;", "uint64_t arm_epoch;", 1);
    assert_ne!(
        moved, text,
        "the header has no `uint32_t arm_epoch;` to move"
    );
    let dir = std::env::temp_dir().join(format!("rtcd-c-header-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("rtcd_wire.h"), moved).unwrap();
    std::fs::write(dir.join("t.c"), "#include \"rtcd_wire.h\"\n").unwrap();
    let out = compile("gcc", &["-std=c11", "-fsyntax-only", "-I.", "t.c"], &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let Some(out) = out else {
        return;
    };
    assert!(
        !out.status.success(),
        "gcc accepted a header with a field moved"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("static assert"), "{err}");
}
