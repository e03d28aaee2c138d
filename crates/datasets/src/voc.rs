//! PASCAL VOC XML annotations: `<annotation><size>...</size><object><name/><bndbox>
//! <xmin/><ymin/><xmax/><ymax/></bndbox></object>...</annotation>`, boxes 1-based inclusive.

use crate::{DatasetError, read_text};
use countertop_core::Box2;
use std::path::Path;

/// One annotated object.
#[derive(Debug, Clone, PartialEq)]
pub struct VocObject {
    /// Class name.
    pub name: String,
    /// The box in countertop's pixel convention.
    pub bbox: Box2,
}

/// Read a VOC XML file.
pub fn read(path: &Path) -> Result<Vec<VocObject>, DatasetError> {
    let text = read_text(path)?;
    let doc = roxmltree::Document::parse(&text)
        .map_err(|e| DatasetError::format(path, None, format!("not valid XML: {e}")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "annotation" {
        return Err(DatasetError::format(
            path,
            None,
            format!("root element is <{}>, expected <annotation>", root.tag_name().name()),
        ));
    }
    let line_of = |n: roxmltree::Node| Some(doc.text_pos_at(n.range().start).row as usize);
    fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
        n.children().find(|c| c.has_tag_name(tag))
    }
    let mut out = Vec::new();
    for obj in root.children().filter(|n| n.has_tag_name("object")) {
        let name = child(obj, "name")
            .and_then(|n| n.text())
            .map(|t| t.trim().to_string())
            .ok_or_else(|| DatasetError::format(path, line_of(obj), "<object> without <name>"))?;
        let bb = child(obj, "bndbox")
            .ok_or_else(|| DatasetError::format(path, line_of(obj), format!("object {name:?} has no <bndbox>")))?;
        let mut v = [0f32; 4];
        for (k, tag) in ["xmin", "ymin", "xmax", "ymax"].iter().enumerate() {
            let t = child(bb, tag).and_then(|n| n.text()).ok_or_else(|| {
                DatasetError::format(path, line_of(bb), format!("object {name:?}: <bndbox> has no <{tag}>"))
            })?;
            v[k] = t.trim().parse().map_err(|_| {
                DatasetError::format(path, line_of(bb), format!("object {name:?}: <{tag}> is {t:?}, expected a number"))
            })?;
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(DatasetError::format(path, line_of(bb), format!("object {name:?}: box {v:?} is not finite")));
        }
        if v[2] < v[0] || v[3] < v[1] {
            return Err(DatasetError::format(path, line_of(bb), format!("object {name:?}: box {v:?} has max < min")));
        }
        out.push(VocObject { name, bbox: Box2::from_one_based_inclusive(v[0], v[1], v[2], v[3]) });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_boxes_and_rejects_broken_ones() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.xml");
        std::fs::write(&p, "<annotation><object><name>red_bull</name><bndbox><xmin>1</xmin><ymin>2</ymin><xmax>10</xmax><ymax>20</ymax></bndbox></object></annotation>").unwrap();
        let o = read(&p).unwrap();
        assert_eq!(o[0].name, "red_bull");
        assert_eq!(o[0].bbox, Box2::new(0.0, 1.0, 10.0, 20.0));
        for (text, msg) in [
            ("<annotation><object><name>x</name></object></annotation>", "no <bndbox>"),
            (
                "<annotation><object><name>x</name><bndbox><xmin>a</xmin><ymin>2</ymin><xmax>10</xmax><ymax>20</ymax></bndbox></object></annotation>",
                "expected a number",
            ),
            ("<annotation><object><name>x</name><bndbox><xmin>1</xmin></bndbox></object></annotation>", "no <ymin>"),
            ("<annotation><object>", "not valid XML"),
            ("<foo/>", "expected <annotation>"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = read(&p).unwrap_err().to_string();
            assert!(e.contains("a.xml") && e.contains(msg), "{e}");
        }
    }
}
