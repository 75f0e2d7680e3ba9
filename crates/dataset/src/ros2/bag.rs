//! Reading the messages of a ROS 2 bag: a rosbag2 folder (`metadata.yaml` and its storage
//! files) or one `.mcap` file.
//!
//! MCAP files are read with the [`mcap`] crate (chunk compression zstd and lz4 with the
//! `bag-compression` feature, on by default). `SQLite3` storage (`.db3`, the rosbag2 default
//! before Iron) is read with `rusqlite` when the `sqlite` feature is on; without it a `.db3`
//! bag is refused with the conversion command. The storage files are self-describing, so
//! `metadata.yaml` is only required to be there (it marks a bag folder): the files of the
//! folder (`*.mcap` or `*.db3`, a split bag's several files) are read in name order and the
//! importer orders each topic's messages by log time.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result};

/// Storage format of a bag file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Storage {
    /// MCAP (`.mcap`).
    Mcap,
    /// rosbag2 `SQLite3` (`.db3`).
    Sqlite3,
}

/// One message of a bag, borrowed from the storage.
#[derive(Debug, Clone, Copy)]
pub struct BagMessage<'a> {
    /// Topic name.
    pub topic: &'a str,
    /// Message type (`sensor_msgs/msg/LaserScan`); empty if the file names none.
    pub type_name: &'a str,
    /// Serialisation (`cdr` in ROS 2).
    pub encoding: &'a str,
    /// Log (receive) time, ns since the Unix epoch.
    pub log_time: u64,
    /// The serialised message.
    pub data: &'a [u8],
}

/// The storage files of a bag.
#[derive(Debug, Clone)]
pub struct BagFiles {
    /// What the user named (folder or file).
    pub path: PathBuf,
    /// The files, in reading order.
    pub files: Vec<(PathBuf, Storage)>,
}

fn storage_of(p: &Path) -> Option<Storage> {
    match p.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Some(Storage::Mcap),
        Some("db3") => Some(Storage::Sqlite3),
        _ => None,
    }
}

/// Finds the storage files of a bag folder or file.
///
/// # Errors
/// A missing path, a folder without `metadata.yaml` or without storage files, compressed
/// storage files (`.mcap.zstd`, rosbag2's file compression), a file of another kind.
pub fn open(path: &Path) -> Result<BagFiles> {
    let meta = std::fs::metadata(path).map_err(|e| DatasetError::io(path, e))?;
    if meta.is_file() {
        let Some(s) = storage_of(path) else {
            return Err(DatasetError::invalid(
                path,
                "file name",
                "not a ROS 2 bag: expected a bag folder (with metadata.yaml), a .mcap or a \
                 .db3 file",
            ));
        };
        return Ok(BagFiles {
            path: path.to_owned(),
            files: vec![(path.to_owned(), s)],
        });
    }
    if !path.join("metadata.yaml").is_file() {
        return Err(DatasetError::invalid(
            path,
            "metadata.yaml",
            "not a rosbag2 folder (no metadata.yaml)",
        ));
    }
    let mut files = Vec::new();
    let entries = std::fs::read_dir(path).map_err(|e| DatasetError::io(path, e))?;
    for e in entries {
        let p = e.map_err(|e| DatasetError::io(path, e))?.path();
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
        let name = name.unwrap_or_default();
        if name.ends_with(".mcap.zstd") || name.ends_with(".db3.zstd") {
            return Err(DatasetError::invalid(
                &p,
                "storage",
                "file-compressed bag (rosbag2 --compression-mode file): decompress it first, \
                 e.g. `ros2 bag decompress` or `zstd -d`",
            ));
        }
        if let Some(s) = storage_of(&p) {
            files.push((p, s));
        }
    }
    files.sort_by(|a, b| a.0.cmp(&b.0));
    if files.is_empty() {
        return Err(DatasetError::invalid(
            path,
            "storage",
            "no .mcap or .db3 file in the bag folder",
        ));
    }
    if files.iter().any(|f| f.1 != files[0].1) {
        return Err(DatasetError::invalid(
            path,
            "storage",
            "both .mcap and .db3 files in the bag folder: one storage per bag",
        ));
    }
    Ok(BagFiles {
        path: path.to_owned(),
        files,
    })
}

/// Calls `f` on every message of every file, in storage order.
///
/// # Errors
/// The file cannot be read, is cut or malformed (the file and what is wrong), or `f`'s error.
pub fn for_each_message(
    bag: &BagFiles,
    f: &mut dyn FnMut(&Path, &BagMessage<'_>) -> Result<()>,
) -> Result<()> {
    for (file, storage) in &bag.files {
        match storage {
            Storage::Mcap => read_mcap(file, f)?,
            Storage::Sqlite3 => read_sqlite(file, f)?,
        }
    }
    Ok(())
}

fn mcap_error(file: &Path, e: &mcap::McapError) -> DatasetError {
    let hint = match e {
        mcap::McapError::UnsupportedCompression(c) => format!(
            "chunks compressed with {c}: this build reads uncompressed MCAP only (enable the \
             `bag-compression` feature, or convert with `mcap compress --compression none`)"
        ),
        mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc => {
            "the file is cut short (truncated MCAP; a recording that did not finish can be \
             repaired with `mcap recover`)"
                .to_owned()
        }
        other => format!("not a valid MCAP file: {other}"),
    };
    DatasetError::invalid(file, "MCAP", hint)
}

fn read_mcap(file: &Path, f: &mut dyn FnMut(&Path, &BagMessage<'_>) -> Result<()>) -> Result<()> {
    let bytes = std::fs::read(file).map_err(|e| DatasetError::io(file, e))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| mcap_error(file, &e))?;
    for m in stream {
        let m = m.map_err(|e| mcap_error(file, &e))?;
        let type_name = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        f(
            file,
            &BagMessage {
                topic: &m.channel.topic,
                type_name,
                encoding: &m.channel.message_encoding,
                log_time: m.log_time,
                data: &m.data,
            },
        )?;
    }
    // The stream ends at the footer; a file cut at a record boundary ends without one.
    if !has_footer(&bytes) {
        return Err(DatasetError::invalid(
            file,
            "MCAP",
            "the file is cut short (no footer and end magic; a recording that did not finish \
             can be repaired with `mcap recover`)",
        ));
    }
    Ok(())
}

/// Whether the file ends with the MCAP footer record and magic.
fn has_footer(bytes: &[u8]) -> bool {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    // footer record: opcode 0x02, length 20, summary start, summary offset start, crc
    let n = bytes.len();
    n >= 2 * MAGIC.len() + 29 && &bytes[n - MAGIC.len()..] == MAGIC && bytes[n - 37] == 0x02
}

#[cfg(feature = "sqlite")]
fn read_sqlite(file: &Path, f: &mut dyn FnMut(&Path, &BagMessage<'_>) -> Result<()>) -> Result<()> {
    use rusqlite::{Connection, OpenFlags};
    let bad = |e: rusqlite::Error| {
        DatasetError::invalid(
            file,
            "SQLite3",
            format!("not a readable rosbag2 database: {e}"),
        )
    };
    let db = Connection::open_with_flags(file, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(bad)?;
    let mut topics: BTreeMap<i64, (String, String, String)> = BTreeMap::new();
    {
        let mut q = db
            .prepare("SELECT id, name, type, serialization_format FROM topics")
            .map_err(bad)?;
        let rows = q
            .query_map([], |r| Ok((r.get(0)?, (r.get(1)?, r.get(2)?, r.get(3)?))))
            .map_err(bad)?;
        for row in rows {
            let (id, t) = row.map_err(bad)?;
            topics.insert(id, t);
        }
    }
    let mut q = db
        .prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        .map_err(bad)?;
    let mut rows = q.query([]).map_err(bad)?;
    while let Some(row) = rows.next().map_err(bad)? {
        let id: i64 = row.get(0).map_err(bad)?;
        let t: i64 = row.get(1).map_err(bad)?;
        let data = row
            .get_ref(2)
            .map_err(bad)?
            .as_blob()
            .map_err(|e| bad(e.into()))?;
        let Some((topic, type_name, encoding)) = topics.get(&id) else {
            return Err(DatasetError::invalid(
                file,
                "messages",
                format!("a message of topic id {id}, which the topics table does not list"),
            ));
        };
        f(
            file,
            &BagMessage {
                topic,
                type_name,
                encoding,
                log_time: u64::try_from(t).unwrap_or(0),
                data,
            },
        )?;
    }
    Ok(())
}

#[cfg(not(feature = "sqlite"))]
fn read_sqlite(
    file: &Path,
    _f: &mut dyn FnMut(&Path, &BagMessage<'_>) -> Result<()>,
) -> Result<()> {
    Err(DatasetError::invalid(
        file,
        "storage",
        "SQLite3 (.db3) bags are not read by this build: convert it to MCAP with `ros2 bag \
         convert` (or `rosbags-convert --dst-storage mcap`), or build with the `sqlite` feature",
    ))
}

/// One topic of a bag, for `--list`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TopicSummary {
    /// Topic name.
    pub topic: String,
    /// Message type.
    pub type_name: String,
    /// Serialisation format.
    pub encoding: String,
    /// Number of messages.
    pub count: usize,
    /// First log time (ns since the Unix epoch).
    pub first_log_time: u64,
    /// Last log time (ns).
    pub last_log_time: u64,
}

impl TopicSummary {
    /// Messages per second over the topic's span (0 for fewer than two messages).
    pub fn rate(&self) -> f64 {
        let span = self.last_log_time.saturating_sub(self.first_log_time) as f64 * 1e-9;
        if self.count < 2 || span <= 0.0 {
            0.0
        } else {
            (self.count - 1) as f64 / span
        }
    }
}

/// The topics of a bag with their types, message counts and rates.
///
/// # Errors
/// As [`open`] and [`for_each_message`].
pub fn list_topics(path: &Path) -> Result<Vec<TopicSummary>> {
    let bag = open(path)?;
    let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
    for_each_message(&bag, &mut |_, m| {
        let t = topics
            .entry(m.topic.to_owned())
            .or_insert_with(|| TopicSummary {
                topic: m.topic.to_owned(),
                type_name: m.type_name.to_owned(),
                encoding: m.encoding.to_owned(),
                count: 0,
                first_log_time: m.log_time,
                last_log_time: m.log_time,
            });
        t.count += 1;
        t.first_log_time = t.first_log_time.min(m.log_time);
        t.last_log_time = t.last_log_time.max(m.log_time);
        Ok(())
    })?;
    Ok(topics.into_values().collect())
}
