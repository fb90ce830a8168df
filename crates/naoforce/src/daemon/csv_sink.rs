//! The CSV sink: the same columns as `naoforce estimate` writes (the observer's estimate CSV
//! header and row cells), one row per published tick, flushed after every row so a crash
//! loses at most the row being written.

use super::record::TickRecord;
use std::io::Write;
use std::path::Path;

pub struct CsvSink<W: Write> {
    out: std::io::BufWriter<W>,
    rows: u64,
    line: String,
}

impl CsvSink<std::fs::File> {
    pub fn create(path: &Path, columns: &[String]) -> std::io::Result<Self> {
        let file = std::fs::File::create(path)?;
        Self::new(file, columns)
    }
}

impl<W: Write> CsvSink<W> {
    pub fn new(w: W, columns: &[String]) -> std::io::Result<Self> {
        let mut out = std::io::BufWriter::with_capacity(16 * 1024, w);
        writeln!(out, "{}", columns.join(","))?;
        out.flush()?;
        Ok(Self {
            out,
            rows: 0,
            line: String::with_capacity(512),
        })
    }

    pub fn write(&mut self, rec: &TickRecord) -> std::io::Result<()> {
        self.line.clear();
        self.line.push_str(&rec.out.csv_row);
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())?;
        self.out.flush()?;
        self.rows += 1;
        Ok(())
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    #[cfg(test)]
    fn into_inner(self) -> W {
        match self.out.into_inner() {
            Ok(w) => w,
            Err(_) => panic!("flush failed"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::record::StepOutput;

    #[test]
    fn writes_header_then_one_row_per_record() {
        let cols: Vec<String> = vec!["time_s".into(), "force_x_n".into(), "force_y_n".into()];
        let mut sink = CsvSink::new(Vec::new(), &cols).unwrap();
        for i in 0..3 {
            let rec = TickRecord {
                tick: i,
                time_s: i as f64,
                robot_time: false,
                rtt_ms: 0.1,
                out: StepOutput {
                    force_x_n: -1.0,
                    force_y_n: 0.5,
                    support: "double".into(),
                    walking: false,
                    csv_row: format!("{i},-1,0.5"),
                    flags: 0,
                    quality: Vec::new(),
                },
            };
            sink.write(&rec).unwrap();
        }
        assert_eq!(sink.rows, 3);
        let text = String::from_utf8(sink.into_inner()).unwrap();
        assert_eq!(
            text,
            "time_s,force_x_n,force_y_n\n0,-1,0.5\n1,-1,0.5\n2,-1,0.5\n"
        );
    }

    #[test]
    fn each_row_is_flushed_to_the_file_immediately() {
        let dir = std::env::temp_dir().join(format!("naoforce-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("est.csv");
        let cols: Vec<String> = vec!["time_s".into()];
        let mut sink = CsvSink::create(&path, &cols).unwrap();
        let rec = TickRecord {
            tick: 0,
            time_s: 0.0,
            robot_time: false,
            rtt_ms: 0.0,
            out: StepOutput {
                force_x_n: 0.0,
                force_y_n: 0.0,
                support: String::new(),
                walking: false,
                csv_row: "0.5".into(),
                flags: 0,
                quality: Vec::new(),
            },
        };
        sink.write(&rec).unwrap();
        // read while the sink is still open (as after a crash)
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "time_s\n0.5\n");
        drop(sink);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
