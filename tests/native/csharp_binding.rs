//! The C# bindings (bindings/csharp/Rsmt.cs) against the C header (include/rsmt.h).
//!
//! * `declarations_match_header` (always runs, no mono needed): parses the header's function
//!   prototypes, structs, `rsmt_status` values and numeric `#define`s, and Rsmt.cs's
//!   `[DllImport]` declarations, `[StructLayout(Sequential)]` structs, `Status` enum and
//!   `RSMT_*` constants, and fails when a function is missing (or extra), its parameter count or
//!   a parameter's kind differs (pointer / u32 / u64 / size_t / float / status), a declaration
//!   is not Cdecl, a struct's fields differ in name, order or kind, or a constant differs.
//! * `mono_binding_test_passes`: compiles tests/csharp/BindingTest.cs with Rsmt.cs (and
//!   tests/csharp/UnityCoreTest.cs with Rsmt.cs and the Unity package's engine-free Runtime/Core) using
//!   `mcs -unsafe -langversion:7.2 -warnaserror+`, runs it with `mono` against the librsmt that
//!   `cargo test` built (LD_LIBRARY_PATH), on tests/fixtures/tiny.rsmt, and asserts exit 0 and
//!   "N passed, 0 failed". It also compares the struct layouts the program prints (Marshal
//!   SizeOf / OffsetOf) with the C compiler's (a generated C program, `offsetof`). Without `mcs`
//!   it installs mono when `RSMT_INSTALL_MONO=1` (CI), else prints SKIPPED and passes.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::native::{self, lib_dir, output, root};

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("reading {rel}: {e}"))
}

// ------------------------------------------------------------------------------------------
// Parsing

/// Removes `/* */` and `//` comments.
fn strip_comments(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && i + 1 < b.len() && b[i + 1] == b'*' {
            i += 2;
            while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                i += 1;
            }
            i += 2;
            out.push(' ');
        } else if b[i] == b'/' && i + 1 < b.len() && b[i + 1] == b'/' {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'"' {
            // Keep string literals whole (a "//" inside one is not a comment).
            let start = i;
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str(&src[start..i.min(b.len())]);
        } else {
            let ch = src[i..].chars().next().unwrap();
            out.push(ch);
            i += ch.len_utf8();
        }
    }
    out
}

/// The kind of a C or C# type, as far as the ABI cares.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Kind {
    Ptr,
    U32,
    I32,
    U64,
    Usize,
    F32,
    Status,
    Void,
    Array(Box<Kind>, usize),
    Unknown(String),
}

fn c_kind(ty: &str) -> Kind {
    if ty.contains('*') {
        return Kind::Ptr;
    }
    let words: Vec<&str> = ty
        .split_whitespace()
        .filter(|w| *w != "const" && *w != "struct")
        .collect();
    match words.join(" ").as_str() {
        "uint32_t" => Kind::U32,
        "int32_t" => Kind::I32,
        "uint64_t" | "rsmt_model" | "rsmt_style" | "rsmt_character" | "rsmt_retarget"
        | "rsmt_batch_job" => Kind::U64,
        "size_t" => Kind::Usize,
        "float" => Kind::F32,
        "rsmt_status" | "enum rsmt_status" => Kind::Status,
        "void" => Kind::Void,
        other => Kind::Unknown(format!("C `{other}`")),
    }
}

fn cs_kind(ty: &str) -> Kind {
    let ty = ty.trim();
    if ty.contains('*') || ty.ends_with("[]") {
        return Kind::Ptr;
    }
    let words: Vec<&str> = ty.split_whitespace().collect();
    if matches!(words.first(), Some(&"ref") | Some(&"out") | Some(&"in")) {
        return Kind::Ptr;
    }
    match words.join(" ").as_str() {
        "uint" | "UInt32" => Kind::U32,
        "int" | "Int32" => Kind::I32,
        "ulong" | "UInt64" => Kind::U64,
        "UIntPtr" => Kind::Usize,
        "IntPtr" => Kind::Ptr,
        "float" | "Single" => Kind::F32,
        "Status" => Kind::Status,
        "void" => Kind::Void,
        other => Kind::Unknown(format!("C# `{other}`")),
    }
}

/// Splits `type name` (name last; `name[3]` gives an array).
fn split_decl(decl: &str) -> (String, String, Option<usize>) {
    let decl = decl.trim();
    let (decl, len) = match (decl.find('['), decl.find(']')) {
        (Some(a), Some(b)) if b > a => {
            let n = decl[a + 1..b].trim().parse().ok();
            (decl[..a].trim(), n)
        }
        _ => (decl, None),
    };
    let cut = decl
        .rfind(|c: char| !(c.is_alphanumeric() || c == '_' || c == '@'))
        .map(|i| i + 1)
        .unwrap_or(0);
    (
        decl[..cut].trim().to_string(),
        decl[cut..].trim_start_matches('@').to_string(),
        len,
    )
}

#[derive(Debug)]
struct Func {
    ret: Kind,
    params: Vec<(String, Kind)>,
}

fn params_of(list: &str, kind: fn(&str) -> Kind) -> Vec<(String, Kind)> {
    let list = list.trim();
    if list.is_empty() || list == "void" {
        return Vec::new();
    }
    list.split(',')
        .map(|p| {
            let (ty, name, _) = split_decl(p);
            (name, kind(&ty))
        })
        .collect()
}

/// (name of each struct, its fields: name and kind), in declaration order.
type Structs = BTreeMap<String, Vec<(String, Kind)>>;

struct Header {
    funcs: BTreeMap<String, Func>,
    structs: Structs,
    statuses: BTreeMap<String, u64>,
    defines: BTreeMap<String, u64>,
}

/// The body between the `{` at or after `from` and its matching `}`; returns (body, end).
fn braced(text: &str, from: usize) -> (String, usize) {
    let open = from + text[from..].find('{').expect("no {");
    let mut depth = 0;
    for (i, c) in text[open..].char_indices() {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return (text[open + 1..open + i].to_string(), open + i + 1);
                }
            }
            _ => {}
        }
    }
    panic!("unbalanced braces");
}

fn parse_number(s: &str) -> Option<u64> {
    let s = s.trim().trim_end_matches(['u', 'U', 'l', 'L']);
    if let Some(hex) = s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        u64::from_str_radix(hex, 16).ok()
    } else {
        s.parse().ok()
    }
}

fn parse_header(src: &str) -> Header {
    let text = strip_comments(src);
    let mut defines = BTreeMap::new();
    let mut body = String::new();
    for line in text.lines() {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix("#define") {
            let mut it = rest.split_whitespace();
            if let (Some(name), Some(value)) = (it.next(), it.next())
                && let Some(v) = parse_number(value)
            {
                defines.insert(name.to_string(), v);
            }
        } else if !t.starts_with('#') {
            body.push_str(line);
            body.push('\n');
        }
    }
    let mut text = body.replace("extern \"C\" {", " ");

    // Structs.
    let mut structs = Structs::new();
    while let Some(at) = text.find("typedef struct ") {
        let (inner, end) = braced(&text, at);
        let name = text[at + "typedef struct ".len()..]
            .split(|c: char| c.is_whitespace() || c == '{')
            .next()
            .unwrap()
            .to_string();
        let semi = end + text[end..].find(';').unwrap();
        let fields = inner
            .split(';')
            .filter(|f| !f.trim().is_empty())
            .map(|f| {
                let (ty, fname, len) = split_decl(f);
                let k = c_kind(&ty);
                (
                    fname,
                    len.map_or(k.clone(), |n| Kind::Array(Box::new(k), n)),
                )
            })
            .collect();
        structs.insert(name, fields);
        text.replace_range(at..semi + 1, " ");
    }

    // The status enum.
    let mut statuses = BTreeMap::new();
    if let Some(at) = text.find("enum rsmt_status") {
        let (inner, end) = braced(&text, at);
        for item in inner.split(',') {
            if let Some((n, v)) = item.split_once('=') {
                statuses.insert(n.trim().to_string(), parse_number(v).expect("status value"));
            }
        }
        let semi = end + text[end..].find(';').unwrap();
        text.replace_range(at..semi + 1, " ");
    }

    // Function prototypes.
    let mut funcs = BTreeMap::new();
    for stmt in text.split(';') {
        let stmt = stmt.replace('}', " ");
        let Some(open) = stmt.find('(') else { continue };
        let head = stmt[..open].trim();
        let name_start = head
            .rfind(|c: char| !(c.is_alphanumeric() || c == '_'))
            .map_or(0, |i| i + 1);
        let name = &head[name_start..];
        if !name.starts_with("rsmt_") {
            continue;
        }
        let close = stmt.rfind(')').expect("no )");
        let ret = c_kind(&head[..name_start]);
        let params = params_of(&stmt[open + 1..close], c_kind);
        funcs.insert(name.to_string(), Func { ret, params });
    }
    Header {
        funcs,
        structs,
        statuses,
        defines,
    }
}

fn snake(pascal: &str) -> String {
    let mut s = String::new();
    for (i, c) in pascal.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            s.push('_');
        }
        s.extend(c.to_lowercase());
    }
    s
}

struct CSharp {
    funcs: BTreeMap<String, Func>,
    not_cdecl: Vec<String>,
    structs: Structs,
    statuses: BTreeMap<String, u64>,
    consts: BTreeMap<String, u64>,
}

fn parse_csharp(src: &str) -> CSharp {
    let text = strip_comments(src);
    let mut funcs = BTreeMap::new();
    let mut not_cdecl = Vec::new();
    let mut rest = text.as_str();
    while let Some(at) = rest.find("[DllImport(") {
        let after = &rest[at..];
        let semi = after.find(';').expect("DllImport without ;");
        let decl = &after[..semi];
        let attr_end = decl.find(")]").expect("DllImport attribute");
        let attr = &decl[..attr_end];
        let ext = decl.find("extern ").expect("DllImport without extern") + "extern ".len();
        let sig = &decl[ext..];
        let open = sig.find('(').unwrap();
        let close = sig.rfind(')').unwrap();
        let (ret, name, _) = split_decl(&sig[..open]);
        if !attr.contains("CallingConvention.Cdecl") {
            not_cdecl.push(name.clone());
        }
        let params = params_of(&sig[open + 1..close], cs_kind);
        funcs.insert(
            name,
            Func {
                ret: cs_kind(&ret),
                params,
            },
        );
        rest = &after[semi..];
    }

    let mut structs = Structs::new();
    let mut from = 0;
    while let Some(off) = text[from..].find("[StructLayout(LayoutKind.Sequential)]") {
        let at = from + off;
        let s = at + text[at..].find("struct ").unwrap() + "struct ".len();
        let name: String = text[s..]
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let (inner, end) = braced(&text, s);
        let fields = inner
            .split(';')
            .filter_map(|f| {
                let f = f.trim();
                let f = f.strip_prefix("public ")?;
                let (f, fixed) = match f.strip_prefix("fixed ") {
                    Some(r) => (r, true),
                    None => (f, false),
                };
                let (ty, fname, len) = split_decl(f);
                let k = cs_kind(&ty);
                let k = match len {
                    Some(n) if fixed => Kind::Array(Box::new(k), n),
                    _ => k,
                };
                Some((snake(&fname), k))
            })
            .collect();
        structs.insert(format!("rsmt_{}", snake(&name)), fields);
        from = end;
    }

    let mut statuses = BTreeMap::new();
    if let Some(at) = text.find("public enum Status") {
        let (inner, _) = braced(&text, at);
        for item in inner.split(',') {
            if let Some((n, v)) = item.split_once('=') {
                let c = format!("RSMT_STATUS_{}", snake(n.trim()).to_uppercase());
                statuses.insert(c, parse_number(v).expect("C# status value"));
            }
        }
    }

    let mut consts = BTreeMap::new();
    for stmt in text.split(';') {
        let Some(at) = stmt.rfind("public const uint ") else {
            continue;
        };
        if let Some(r) = stmt[at..].strip_prefix("public const uint ")
            && let Some((n, v)) = r.split_once('=')
            && n.trim().starts_with("RSMT_")
        {
            consts.insert(
                n.trim().to_string(),
                parse_number(v).expect("C# const value"),
            );
        }
    }
    CSharp {
        funcs,
        not_cdecl,
        structs,
        statuses,
        consts,
    }
}

#[test]
fn parsers_work_on_samples() {
    let h = parse_header(
        "/* x */\n#define RSMT_A 4\ntypedef struct rsmt_v { uint32_t struct_size; const float *p; float v[3]; } rsmt_v;\n\
         enum rsmt_status\n#if defined(__cplusplus)\n  : uint32_t\n#endif\n { RSMT_STATUS_OK = 0, RSMT_STATUS_IO = 304, };\n\
         #ifdef __cplusplus\nextern \"C\" {\n#endif\n/** doc (not a proto); */\nuint32_t rsmt_f(void);\n\
         const char *rsmt_g(uint32_t s);\nrsmt_status rsmt_h(rsmt_model m,\n  const struct rsmt_v *v, size_t n);\n#ifdef __cplusplus\n}\n#endif\n",
    );
    assert_eq!(h.defines["RSMT_A"], 4);
    assert_eq!(h.statuses["RSMT_STATUS_IO"], 304);
    assert_eq!(h.funcs.len(), 3, "{:?}", h.funcs);
    assert_eq!(h.funcs["rsmt_f"].params.len(), 0);
    assert_eq!(h.funcs["rsmt_g"].ret, Kind::Ptr);
    let p: Vec<Kind> = h.funcs["rsmt_h"]
        .params
        .iter()
        .map(|p| p.1.clone())
        .collect();
    assert_eq!(p, [Kind::U64, Kind::Ptr, Kind::Usize]);
    assert_eq!(
        h.structs["rsmt_v"],
        [
            ("struct_size".to_string(), Kind::U32),
            ("p".to_string(), Kind::Ptr),
            ("v".to_string(), Kind::Array(Box::new(Kind::F32), 3))
        ]
    );
    let c = parse_csharp(
        "public enum Status : uint { Ok = 0, Io = 304, }\n[StructLayout(LayoutKind.Sequential)]\n\
         public unsafe struct V { public uint StructSize; /// <summary>x;</summary>\n public float* P; public fixed float V[3]; }\n\
         public const uint RSMT_A = 4;\n[DllImport(Lib, CallingConvention = CallingConvention.Cdecl)]\n\
         public static extern Status rsmt_h(ulong m, ClipView* v, UIntPtr n);\n[DllImport(Lib)] static extern IntPtr rsmt_g(uint s);",
    );
    assert_eq!(c.statuses["RSMT_STATUS_IO"], 304);
    assert_eq!(c.consts["RSMT_A"], 4);
    assert_eq!(c.structs["rsmt_v"], h.structs["rsmt_v"]);
    let p: Vec<Kind> = c.funcs["rsmt_h"]
        .params
        .iter()
        .map(|p| p.1.clone())
        .collect();
    assert_eq!(p, [Kind::U64, Kind::Ptr, Kind::Usize]);
    assert_eq!(c.not_cdecl, ["rsmt_g"]);
}

#[test]
fn declarations_match_header() {
    let h = parse_header(&read("include/rsmt.h"));
    let c = parse_csharp(&read("bindings/csharp/Rsmt.cs"));
    assert!(
        h.funcs.len() >= 30,
        "parsed only {} header functions",
        h.funcs.len()
    );
    let mut problems = Vec::new();

    for (name, f) in &h.funcs {
        let Some(g) = c.funcs.get(name) else {
            problems.push(format!(
                "{name}: in rsmt.h but has no [DllImport] in Rsmt.cs"
            ));
            continue;
        };
        if f.params.len() != g.params.len() {
            problems.push(format!(
                "{name}: {} parameters in rsmt.h, {} in Rsmt.cs",
                f.params.len(),
                g.params.len()
            ));
            continue;
        }
        if f.ret != g.ret {
            problems.push(format!(
                "{name}: returns {:?} in rsmt.h, {:?} in Rsmt.cs",
                f.ret, g.ret
            ));
        }
        for (i, (a, b)) in f.params.iter().zip(&g.params).enumerate() {
            if a.1 != b.1 {
                problems.push(format!(
                    "{name}: parameter {i} ({}) is {:?} in rsmt.h, {:?} ({}) in Rsmt.cs",
                    a.0, a.1, b.1, b.0
                ));
            }
        }
    }
    for name in c.funcs.keys() {
        if !h.funcs.contains_key(name) {
            problems.push(format!("{name}: [DllImport] in Rsmt.cs but not in rsmt.h"));
        }
    }
    for name in &c.not_cdecl {
        problems.push(format!(
            "{name}: [DllImport] without CallingConvention.Cdecl"
        ));
    }
    for (name, fields) in &h.structs {
        match c.structs.get(name) {
            None => problems.push(format!(
                "struct {name}: no [StructLayout(Sequential)] mirror"
            )),
            Some(g) if g != fields => problems.push(format!(
                "struct {name}: fields differ\n    rsmt.h:  {fields:?}\n    Rsmt.cs: {g:?}"
            )),
            Some(_) => {}
        }
    }
    for name in c.structs.keys() {
        if !h.structs.contains_key(name) {
            problems.push(format!("struct {name}: in Rsmt.cs but not in rsmt.h"));
        }
    }
    if h.statuses != c.statuses {
        problems.push(format!(
            "rsmt_status differs:\n    rsmt.h:  {:?}\n    Rsmt.cs: {:?}",
            h.statuses, c.statuses
        ));
    }
    for (name, v) in &h.defines {
        match c.consts.get(name) {
            Some(w) if w == v => {}
            Some(w) => problems.push(format!("{name}: {v} in rsmt.h, {w} in Rsmt.cs")),
            None => problems.push(format!("{name}: no `public const uint {name}` in Rsmt.cs")),
        }
    }
    for name in c.consts.keys() {
        if !h.defines.contains_key(name) {
            problems.push(format!("{name}: in Rsmt.cs but not in rsmt.h"));
        }
    }
    println!(
        "checked {} functions, {} structs, {} statuses, {} constants",
        h.funcs.len(),
        h.structs.len(),
        h.statuses.len(),
        h.defines.len()
    );
    assert!(
        problems.is_empty(),
        "bindings/csharp/Rsmt.cs is out of step with include/rsmt.h:\n  {}",
        problems.join("\n  ")
    );
}

// ------------------------------------------------------------------------------------------
// Running under mono

fn works(cmd: &str, arg: &str) -> bool {
    Command::new(cmd)
        .arg(arg)
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// apt-get install mono (as root, or through `sudo -n`), running `apt-get update` if needed.
fn install_mono() {
    let root_user = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    let apt = |args: &[&str]| -> bool {
        let mut cmd = if root_user {
            Command::new("apt-get")
        } else {
            let mut c = Command::new("sudo");
            c.args(["-n", "apt-get"]);
            c
        };
        cmd.args(args).env("DEBIAN_FRONTEND", "noninteractive");
        let (ok, text) = output(&mut cmd, "apt-get");
        if !ok {
            eprintln!("apt-get {args:?} failed:\n{text}");
        }
        ok
    };
    let install = [
        "install",
        "-y",
        "--no-install-recommends",
        "mono-mcs",
        "mono-runtime",
    ];
    if !apt(&install) {
        assert!(apt(&["update"]), "apt-get update failed");
        assert!(apt(&install), "installing mono failed");
    }
}

fn c_layouts(structs: &Structs, dir: &Path) -> BTreeSet<String> {
    let mut src = String::from(
        "#include <stddef.h>\n#include <stdio.h>\n#include \"rsmt.h\"\nint main(void) {\n",
    );
    for (name, fields) in structs {
        src += &format!("    printf(\"layout {name} size %zu\\n\", sizeof({name}));\n");
        for (f, _) in fields {
            src += &format!("    printf(\"layout {name}.{f} %zu\\n\", offsetof({name}, {f}));\n");
        }
    }
    src += "    return 0;\n}\n";
    let c_file = dir.join("layouts.c");
    let exe = dir.join("layouts");
    std::fs::write(&c_file, src).unwrap();
    let target = env!("RSMT_TARGET");
    let mut cmd = cc::Build::new()
        .target(target)
        .host(target)
        .opt_level(0)
        .cargo_metadata(false)
        .warnings(false)
        .get_compiler()
        .to_command();
    cmd.arg(format!("-I{}", root().join("include").display()))
        .arg(&c_file)
        .arg("-o")
        .arg(&exe);
    let (ok, text) = output(&mut cmd, "compiling the layout program");
    assert!(ok, "compiling {} failed:\n{text}", c_file.display());
    let (ok, text) = output(&mut Command::new(&exe), "running the layout program");
    assert!(ok, "{text}");
    text.lines()
        .filter(|l| l.starts_with("layout "))
        .map(str::to_string)
        .collect()
}

#[test]
fn mono_binding_test_passes() {
    if !works("mcs", "--version") {
        if std::env::var("RSMT_INSTALL_MONO").as_deref() == Ok("1") {
            install_mono();
            assert!(
                works("mcs", "--version"),
                "mcs still missing after installing mono"
            );
        } else {
            eprintln!(
                "SKIPPED: mono's C# compiler `mcs` is not installed. Install it with \
                 `apt-get install -y --no-install-recommends mono-mcs mono-runtime`, or run \
                 with RSMT_INSTALL_MONO=1 to let this test install it (CI does)."
            );
            return;
        }
    }
    let Some(lib) = lib_dir() else {
        eprintln!("SKIPPED: no librsmt shared library next to the test binary");
        return;
    };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("csharp_binding");
    std::fs::create_dir_all(&dir).unwrap();
    let bindings = root().join("bindings/csharp/Rsmt.cs");
    let mcs = |extra: &[&str], out: &Path, files: &[&Path]| {
        let mut cmd = Command::new("mcs");
        cmd.args(["-unsafe", "-langversion:7.2", "-warnaserror+", "-debug"])
            .args(extra)
            .arg(format!("-out:{}", out.display()))
            .args(files);
        let (ok, text) = output(&mut cmd, "mcs");
        assert!(ok, "mcs {extra:?} failed:\n{text}");
    };
    // The bindings alone, as a library, also with the iOS branch ("__Internal").
    mcs(&["-target:library"], &dir.join("Rsmt.dll"), &[&bindings]);
    mcs(
        &["-target:library", "-define:UNITY_IOS"],
        &dir.join("RsmtIos.dll"),
        &[&bindings],
    );
    let exe = dir.join("BindingTest.exe");
    mcs(
        &[],
        &exe,
        &[&bindings, &root().join("tests/csharp/BindingTest.cs")],
    );

    let mut path = lib.display().to_string();
    if let Ok(old) = std::env::var("LD_LIBRARY_PATH") {
        path = format!("{path}:{old}");
    }
    // Runs a test program on the fixture with the library on the search path; it must pass.
    let run = |exe: &Path, what: &str| -> String {
        let mut cmd = Command::new("mono");
        cmd.arg("--debug")
            .arg(exe)
            .arg(root().join("tests/fixtures/tiny.rsmt"))
            .env("LD_LIBRARY_PATH", &path)
            .env("DYLD_LIBRARY_PATH", &path);
        let (ok, text) = output(&mut cmd, what);
        println!("{text}");
        assert!(ok, "{what} failed:\n{text}");
        native::assert_all_passed(&text);
        text
    };
    let text = run(&exe, "the C# binding test");

    // The engine-free half of the Unity package, compiled with the bindings, against the library.
    let core_dir = root().join("samples/unity/com.rsmt.transitions/Runtime/Core");
    let mut core: Vec<PathBuf> = std::fs::read_dir(&core_dir)
        .unwrap_or_else(|e| panic!("{}: {e}", core_dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "cs"))
        .collect();
    core.sort();
    assert!(!core.is_empty(), "no .cs files in {}", core_dir.display());
    let unity_exe = dir.join("UnityCoreTest.exe");
    let test_cs = root().join("tests/csharp/UnityCoreTest.cs");
    let mut files: Vec<&Path> = vec![&bindings, &test_cs];
    files.extend(core.iter().map(PathBuf::as_path));
    mcs(&[], &unity_exe, &files);
    run(&unity_exe, "the Unity core test");
    // The MonoBehaviours and the sample, type-checked against a stub of the UnityEngine types
    // they use (compiled, not run).
    let pkg = root().join("samples/unity/com.rsmt.transitions");
    let stub = root().join("tests/csharp/UnityEngineStub.cs");
    let scripts = [
        pkg.join("Runtime/RsmtWorld.cs"),
        pkg.join("Runtime/RsmtCharacter.cs"),
        pkg.join("Samples~/Basic/RsmtWanderDemo.cs"),
    ];
    let mut files: Vec<&Path> = vec![&bindings, &stub];
    files.extend(core.iter().map(PathBuf::as_path));
    files.extend(scripts.iter().map(PathBuf::as_path));
    mcs(&["-target:library"], &dir.join("RsmtUnity.dll"), &files);

    // Struct layouts: Marshal's against the C compiler's.
    let cs: BTreeSet<String> = text
        .lines()
        .filter(|l| l.starts_with("layout "))
        .map(str::to_string)
        .collect();
    let header = parse_header(&read("include/rsmt.h"));
    let c = c_layouts(&header.structs, &dir);
    assert!(!c.is_empty());
    let only_c: Vec<_> = c.difference(&cs).collect();
    let only_cs: Vec<_> = cs.difference(&c).collect();
    assert!(
        only_c.is_empty() && only_cs.is_empty(),
        "struct layouts differ\n  C only:  {only_c:?}\n  C# only: {only_cs:?}"
    );
}
