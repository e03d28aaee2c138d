//! Reading recordings back: the entity tree of an `.rrd` file, for tests and `countertop
//! inspect`.

use crate::RecordError;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Entity path to the archetype field names logged there (`Points3D:positions`, ...).
pub type EntityTree = BTreeMap<String, BTreeSet<String>>;

/// Whether an `.rrd` file ends with Rerun's stream footer, as a recording that was finished
/// does; one without it was cut short (a killed run, a partial copy).
pub fn has_footer(path: &Path) -> Result<bool, RecordError> {
    use std::io::{Read, Seek, SeekFrom};
    let io = |e: &dyn std::fmt::Display| RecordError::Io { path: path.display().to_string(), message: e.to_string() };
    let mut file = std::fs::File::open(path).map_err(|e| io(&e))?;
    let len = file.metadata().map_err(|e| io(&e))?.len();
    if len < 12 {
        return Ok(false);
    }
    // The footer's fixed part, at the very end: FourCC, identifier, entry count.
    let mut tail = [0u8; 12];
    file.seek(SeekFrom::End(-12)).map_err(|e| io(&e))?;
    file.read_exact(&mut tail).map_err(|e| io(&e))?;
    Ok(tail[..4] == re_log_encoding::RRD_FOURCC && tail[4..8] == re_log_encoding::StreamFooter::RRD_IDENTIFIER)
}

/// Decode an `.rrd` file and list its entities and their components. A file too short for
/// the stream header, or one that holds no recording, is an error (not an empty tree).
pub fn entity_tree(path: &Path) -> Result<EntityTree, RecordError> {
    let io = |e: &dyn std::fmt::Display| RecordError::Io { path: path.display().to_string(), message: e.to_string() };
    let file = std::fs::File::open(path).map_err(|e| io(&e))?;
    let len = file.metadata().map_err(|e| io(&e))?.len();
    let header = re_log_encoding::StreamHeader::ENCODED_SIZE_BYTES as u64;
    if len < header {
        return Err(io(&format!("{len} bytes: not a recording (an .rrd starts with a {header}-byte stream header)")));
    }
    let decoder = re_log_encoding::DecoderApp::decode_eager(std::io::BufReader::new(file)).map_err(|e| io(&e))?;
    let mut tree = EntityTree::new();
    let mut messages = 0usize;
    for msg in decoder {
        let msg = msg.map_err(|e| {
            if has_footer(path).unwrap_or(false) {
                io(&e)
            } else {
                io(&format!("{e} (no stream footer: the recording was cut short)"))
            }
        })?;
        messages += 1;
        if let re_log_types::LogMsg::ArrowMsg(store, arrow) = &msg {
            if store.kind() != re_log_types::StoreKind::Recording {
                continue;
            }
            let chunk = re_chunk::Chunk::from_arrow_msg(arrow).map_err(|e| io(&e))?;
            let path = chunk.entity_path().to_string();
            let entry = tree.entry(path.trim_start_matches('/').to_string()).or_default();
            for d in chunk.component_descriptors() {
                entry.insert(d.display_name().to_string());
            }
        }
    }
    if messages == 0 {
        return Err(io(&"holds no recording messages (an empty or cut-off stream)"));
    }
    Ok(tree)
}
