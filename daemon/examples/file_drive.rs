//! A drive of one's own: an actuator process whose output stage writes each output to a text
//! file, one line of values per change (as a DAC's sysfs node or a fieldbus process image would
//! take them). The freshness, limit and latch logic is rtcd's; only `FileDrive` is this file's.
//!
//! cargo run -p rtcd --example file_drive -- /etc/rtcd/rtcd.toml conveyor /tmp/outputs.txt

use std::io::Write;
use std::path::Path;

use rtcd_hal::drive::{Drive, DriveError};

/// The output stage: appends the values it is given, `0` on the safe output.
struct FileDrive {
    file: std::fs::File,
    channels: usize,
}

impl FileDrive {
    fn open(path: &Path, channels: usize) -> Result<Self, DriveError> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| DriveError::Unavailable(format!("{}: {e}", path.display())))?;
        Ok(Self { file, channels })
    }

    fn write_line(&mut self, values: &[f64]) -> Result<(), DriveError> {
        // A fixed-size buffer: the output stage must not allocate on the actuator's loop.
        let mut line = [0u8; 512];
        let mut cursor = std::io::Cursor::new(&mut line[..]);
        for v in values {
            write!(cursor, "{v:.6} ").map_err(|e| DriveError::Refused(e.to_string()))?;
        }
        writeln!(cursor).map_err(|e| DriveError::Refused(e.to_string()))?;
        let n = cursor.position() as usize;
        self.file
            .write_all(&line[..n])
            .map_err(|e| DriveError::Unavailable(e.to_string()))
    }
}

impl Drive for FileDrive {
    fn output(&mut self, values: &[f64]) -> Result<(), DriveError> {
        self.write_line(values)
    }

    fn safe(&mut self) -> Result<(), DriveError> {
        let zeros = [0.0; rtcd_hal::wire::MAX_CHANNELS];
        let n = self.channels;
        self.write_line(&zeros[..n])
    }
}

fn main() -> std::process::ExitCode {
    rtcd::cli::init_logging();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, plant, out] = args.as_slice() else {
        eprintln!("usage: file_drive CONFIG PLANT OUTPUT_FILE");
        return rtcd::cli::exit_code(rtcd::process::EXIT_USAGE);
    };
    let code = rtcd::actuator::run("file_drive", Path::new(config), plant, None, |group| {
        FileDrive::open(Path::new(out), group.channels() as usize)
    });
    rtcd::cli::exit_code(code)
}
