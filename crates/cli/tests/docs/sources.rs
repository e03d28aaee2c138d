//! What the reference pages read from the workspace's sources: every struct's fields with
//! their doc comments and serde attributes, enums' variants, constants and functions, found
//! by parsing each crate's `src/` with syn (rustdoc's JSON output is not on stable Rust).

use quote::ToTokens as _;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use syn::ext::IdentExt as _;

/// A field of a struct, as serde names it.
#[derive(Debug, Clone)]
pub struct Field {
    /// The key (serde's `rename`, else the field's name).
    pub key: String,
    /// Its Rust type, spaces cleaned.
    pub ty: String,
    /// Its doc comment, on one line.
    pub doc: String,
    /// `#[serde(flatten)]`.
    pub flatten: bool,
    /// `#[serde(default)]` or `#[serde(default = "...")]`.
    pub has_default: bool,
    /// `#[serde(skip)]` or `#[serde(skip_deserializing)]`.
    pub skipped: bool,
}

/// A struct with named fields.
#[derive(Debug, Clone)]
pub struct Struct {
    /// The crate it is in (`countertop_runner`).
    pub krate: String,
    /// Its doc comment, on one line.
    pub doc: String,
    /// Its fields, in order.
    pub fields: Vec<Field>,
}

/// An item that is not a struct: a function, a constant, an enum variant.
#[derive(Debug, Clone)]
pub struct Item {
    /// Its name.
    pub name: String,
    /// Its doc comment, on one line.
    pub doc: String,
    /// A constant's value or an enum variant's `#[error("...")]` text, as written.
    pub value: String,
}

/// Everything read from the sources.
#[derive(Default)]
pub struct Sources {
    structs: BTreeMap<String, Vec<Struct>>,
    /// `crate::module` -> its public functions, constants and (for enums) variants.
    modules: BTreeMap<String, Vec<Item>>,
    /// `crate::Enum` -> its variants.
    enums: BTreeMap<String, Vec<Item>>,
}

/// Doc comments on one line: each line trimmed, joined by spaces.
pub fn doc_of(attrs: &[syn::Attribute]) -> String {
    let mut lines = Vec::new();
    for a in attrs {
        if a.path().is_ident("doc")
            && let syn::Meta::NameValue(nv) = &a.meta
            && let syn::Expr::Lit(syn::ExprLit { lit: syn::Lit::Str(s), .. }) = &nv.value
        {
            lines.push(s.value().trim().to_string());
        }
    }
    lines.retain(|l| !l.is_empty());
    // Intra-doc links (`[`Name`]`) read as code.
    lines.join(" ").replace("[`", "`").replace("`]", "`")
}

fn clean_type(ty: &syn::Type) -> String {
    ty.to_token_stream().to_string().replace(' ', "").replace(',', ", ").replace(';', "; ")
}

fn field_of(f: &syn::Field) -> Option<Field> {
    let ident = f.ident.as_ref()?;
    let mut field = Field {
        key: ident.unraw().to_string(),
        ty: clean_type(&f.ty),
        doc: doc_of(&f.attrs),
        flatten: false,
        has_default: false,
        skipped: false,
    };
    for a in &f.attrs {
        if !a.path().is_ident("serde") {
            continue;
        }
        let _ = a.parse_nested_meta(|meta| {
            let name = meta.path.get_ident().map(|i| i.to_string()).unwrap_or_default();
            let value: Option<syn::Expr> =
                if meta.input.peek(syn::Token![=]) { Some(meta.value()?.parse()?) } else { None };
            match name.as_str() {
                "rename" => {
                    if let Some(syn::Expr::Lit(syn::ExprLit { lit: syn::Lit::Str(s), .. })) = value {
                        field.key = s.value();
                    }
                }
                "flatten" => field.flatten = true,
                "default" => field.has_default = true,
                "skip" | "skip_deserializing" => field.skipped = true,
                _ => {}
            }
            Ok(())
        });
    }
    Some(field)
}

impl Sources {
    /// Parse every `.rs` file under `crates/*/src` and `plugins/*/src` of `workspace`.
    pub fn read(workspace: &Path) -> Self {
        let mut s = Sources::default();
        for group in ["crates", "plugins"] {
            let mut dirs: Vec<PathBuf> = std::fs::read_dir(workspace.join(group))
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.join("Cargo.toml").is_file())
                .collect();
            dirs.sort();
            for dir in dirs {
                let manifest: toml::Table =
                    toml::from_str(&std::fs::read_to_string(dir.join("Cargo.toml")).unwrap()).unwrap();
                let krate = manifest["package"]["name"].as_str().unwrap().replace('-', "_");
                let mut files = Vec::new();
                rust_files(&dir.join("src"), &mut files);
                files.sort();
                for file in files {
                    let text = std::fs::read_to_string(&file).unwrap();
                    let parsed =
                        syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: does not parse: {e}", file.display()));
                    let rel = file.strip_prefix(workspace).unwrap_or(&file).to_path_buf();
                    let module = rel
                        .strip_prefix(dir.strip_prefix(workspace).unwrap_or(&dir).join("src"))
                        .map(|m| m.with_extension("").to_string_lossy().replace('/', "::"))
                        .unwrap_or_default();
                    let module = match module.as_str() {
                        "lib" | "main" => krate.clone(),
                        m => format!("{krate}::{}", m.trim_end_matches("::mod")),
                    };
                    s.items(&krate, &module, &parsed.items);
                }
            }
        }
        s
    }

    fn items(&mut self, krate: &str, module: &str, items: &[syn::Item]) {
        for item in items {
            match item {
                syn::Item::Struct(st) => {
                    if let syn::Fields::Named(named) = &st.fields {
                        let fields = named.named.iter().filter_map(field_of).collect();
                        self.structs.entry(st.ident.to_string()).or_default().push(Struct {
                            krate: krate.to_string(),
                            doc: doc_of(&st.attrs),
                            fields,
                        });
                    }
                }
                syn::Item::Enum(en) => {
                    let variants = en
                        .variants
                        .iter()
                        .map(|v| {
                            let value = v
                                .attrs
                                .iter()
                                .find(|a| a.path().is_ident("error"))
                                .and_then(|a| a.parse_args::<syn::LitStr>().ok())
                                .map(|l| l.value())
                                .unwrap_or_default();
                            Item { name: v.ident.to_string(), doc: doc_of(&v.attrs), value }
                        })
                        .collect();
                    self.enums.insert(format!("{krate}::{}", en.ident), variants);
                }
                syn::Item::Fn(f) if matches!(f.vis, syn::Visibility::Public(_)) => {
                    self.modules.entry(module.to_string()).or_default().push(Item {
                        name: f.sig.ident.to_string(),
                        doc: doc_of(&f.attrs),
                        value: String::new(),
                    });
                }
                syn::Item::Const(c) if matches!(c.vis, syn::Visibility::Public(_)) => {
                    self.modules.entry(module.to_string()).or_default().push(Item {
                        name: c.ident.to_string(),
                        doc: doc_of(&c.attrs),
                        value: c.expr.to_token_stream().to_string(),
                    });
                }
                syn::Item::Mod(m) => {
                    if let Some((_, inner)) = &m.content {
                        self.items(krate, &format!("{module}::{}", m.ident), inner);
                    }
                }
                _ => {}
            }
        }
    }

    /// The struct `type_name` names (`std::any::type_name`'s form: `crate::module::Name`, or
    /// a bare name looked up in `krate` first, then anywhere when only one crate has it).
    pub fn find(&self, type_name: &str, krate: Option<&str>) -> Option<&Struct> {
        let base = type_name.split('<').next().unwrap_or(type_name);
        let name = base.rsplit("::").next().unwrap_or(base);
        let krate = if base.contains("::") { base.split("::").next() } else { krate };
        let candidates = self.structs.get(name)?;
        krate
            .and_then(|k| candidates.iter().find(|s| s.krate == k))
            .or_else(|| if candidates.len() == 1 { candidates.first() } else { None })
    }

    /// The struct a field's type holds (through `Option`, `Vec`, maps' values and boxes), if
    /// any is in the sources.
    pub fn inner_struct(&self, ty: &str, krate: &str) -> Option<&Struct> {
        let words: Vec<&str> =
            ty.split(|c: char| !(c.is_alphanumeric() || c == '_')).filter(|w| !w.is_empty()).collect();
        words
            .iter()
            .rev()
            .filter(|w| {
                !matches!(**w, "Option" | "Vec" | "BTreeMap" | "HashMap" | "Box" | "String" | "std" | "collections")
            })
            .find_map(|w| self.find(w, Some(krate)))
    }

    /// A module's public functions and constants (`countertop_record::paths`).
    pub fn module(&self, path: &str) -> &[Item] {
        self.modules.get(path).map_or(&[], Vec::as_slice)
    }

    /// An enum's variants (`countertop_traits::config::ConfigError` is found as
    /// `countertop_traits::ConfigError`).
    pub fn variants(&self, krate: &str, name: &str) -> &[Item] {
        self.enums.get(&format!("{krate}::{name}")).map_or(&[], Vec::as_slice)
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Text for a Markdown table cell: `|` escaped, one line, and `<`, `>` and `&` outside code
/// spans as entities (mdBook would read `<experiment>` as an HTML tag).
pub fn md_cell(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut in_code = false;
    for c in s.chars() {
        match c {
            '`' => {
                in_code = !in_code;
                out.push(c);
            }
            '|' => out.push_str("\\|"),
            '\n' => out.push(' '),
            '<' if !in_code => out.push_str("&lt;"),
            '>' if !in_code => out.push_str("&gt;"),
            '&' if !in_code => out.push_str("&amp;"),
            c => out.push(c),
        }
    }
    out
}
