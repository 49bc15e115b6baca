//! One trace read row by row across its parts (`trace-<plant>.csv`, `trace-<plant>.1.csv`, ...),
//! keeping each row's fields as text: the integer columns reach the MCAP exactly (ns stamps do
//! not fit a float's 53 bits), and only one line is held at a time however long the trace.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::ExportError;
use crate::trace::Columns;

/// The rows of a trace's parts, in order, each checked against the first part's header.
pub struct Parts {
    files: Vec<PathBuf>,
    /// Index in `files` of the part being read.
    part: usize,
    reader: Option<BufReader<File>>,
    header: String,
    columns: Columns,
    line: String,
    /// Line number in the current part of `line` (1: the header).
    line_no: u64,
    fields: Vec<Range<usize>>,
    /// Parts whose last line was cut short (a run killed mid-write): skipped, and said.
    pub truncated: Vec<PathBuf>,
    pub rows: u64,
}

impl Parts {
    /// Opens the first part and reads its header.
    pub fn open(files: Vec<PathBuf>) -> Result<Self, ExportError> {
        let first = files.first().cloned().ok_or(ExportError::NoParts)?;
        let columns = crate::trace::header(&first).map_err(ExportError::Trace)?;
        let header = columns.names().join(",");
        let mut p = Self {
            files,
            part: 0,
            reader: None,
            header,
            columns,
            line: String::new(),
            line_no: 0,
            fields: Vec::new(),
            truncated: Vec::new(),
            rows: 0,
        };
        p.open_part()?;
        Ok(p)
    }

    pub fn columns(&self) -> &Columns {
        &self.columns
    }

    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The part the current row is from, and the row's line number in it.
    pub fn position(&self) -> (&Path, u64) {
        (
            &self.files[self.part.min(self.files.len() - 1)],
            self.line_no,
        )
    }

    /// Field `i` of the current row.
    pub fn field(&self, i: usize) -> &str {
        self.fields
            .get(i)
            .map_or("", |r| self.line[r.clone()].trim())
    }

    fn file(&self) -> &Path {
        &self.files[self.part]
    }

    fn read_err(&self, e: std::io::Error) -> ExportError {
        ExportError::Read {
            file: self.file().to_path_buf(),
            source: e,
        }
    }

    /// Opens part `self.part` and checks its header; an empty part after the first (a rotation
    /// cut off before its header) is skipped.
    fn open_part(&mut self) -> Result<(), ExportError> {
        let f = File::open(self.file()).map_err(|e| self.read_err(e))?;
        let mut r = BufReader::with_capacity(1 << 20, f);
        self.line.clear();
        let n = r.read_line(&mut self.line).map_err(|e| self.read_err(e))?;
        self.line_no = 1;
        if n == 0 && self.part > 0 {
            self.reader = None;
            return Ok(());
        }
        if self.line.trim_end_matches(['\n', '\r']) != self.header {
            return Err(ExportError::HeaderDiffers {
                file: self.file().to_path_buf(),
                first: self.files[0].clone(),
            });
        }
        self.reader = Some(r);
        Ok(())
    }

    /// Reads the next line of the current part into `self.line`; false at its end.
    fn read_line(&mut self) -> Result<bool, ExportError> {
        let Some(r) = self.reader.as_mut() else {
            return Ok(false);
        };
        self.line.clear();
        match r.read_line(&mut self.line) {
            Ok(0) => Ok(false),
            Ok(_) => {
                self.line_no += 1;
                Ok(true)
            }
            Err(e) => Err(self.read_err(e)),
        }
    }

    /// Moves to the next row; false when every part is read. A row with the wrong number of
    /// fields is an error naming its part and line, unless it is the part's last line.
    pub fn next_row(&mut self) -> Result<bool, ExportError> {
        let n = self.columns.names().len();
        loop {
            if !self.read_line()? {
                self.part += 1;
                if self.part == self.files.len() {
                    return Ok(false);
                }
                self.open_part()?;
                continue;
            }
            let text = self.line.trim_end_matches(['\n', '\r']);
            if text.is_empty() {
                continue;
            }
            self.fields.clear();
            let mut start = 0;
            for (i, c) in text.char_indices() {
                if c == ',' {
                    self.fields.push(start..i);
                    start = i + 1;
                }
            }
            self.fields.push(start..text.len());
            if self.fields.len() == n {
                self.rows += 1;
                return Ok(true);
            }
            let (bad, got) = (self.line_no, self.fields.len());
            if self.read_line()? {
                return Err(ExportError::FieldCount {
                    file: self.file().to_path_buf(),
                    line: bad,
                    got,
                    expected: n,
                });
            }
            self.truncated.push(self.file().to_path_buf());
        }
    }
}
