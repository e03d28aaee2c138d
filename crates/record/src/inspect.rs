//! Reading recordings back: the entity tree of an `.rrd` file, for tests and `countertop
//! inspect`.

use crate::RecordError;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Entity path to the archetype field names logged there (`Points3D:positions`, ...).
pub type EntityTree = BTreeMap<String, BTreeSet<String>>;

/// Decode an `.rrd` file and list its entities and their components.
pub fn entity_tree(path: &Path) -> Result<EntityTree, RecordError> {
    let io = |e: &dyn std::fmt::Display| RecordError::Io { path: path.display().to_string(), message: e.to_string() };
    let file = std::fs::File::open(path).map_err(|e| io(&e))?;
    let decoder = re_log_encoding::DecoderApp::decode_eager(std::io::BufReader::new(file)).map_err(|e| io(&e))?;
    let mut tree = EntityTree::new();
    for msg in decoder {
        let msg = msg.map_err(|e| io(&e))?;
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
    Ok(tree)
}
