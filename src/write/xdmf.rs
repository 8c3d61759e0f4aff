//! The XDMF sidecar that lets ParaView open a packing without a plugin.
//!
//! XDMF 3, one `Uniform` grid with `Polyvertex` topology (one vertex cell per
//! sphere), `XYZ` geometry from `/particles/position`, and node attributes
//! `radius` and `id`. Every `DataItem` names the HDF5 file by its bare file
//! name, so the `.h5` / `.xmf` pair can be moved together.
//!
//! Two details follow from reading the XDMF 3 library that ParaView's
//! `Xdmf3Reader` is built on, rather than from the format description:
//!
//! * XDMF 3 takes a topology's cell count from its connectivity array and
//!   ignores `NumberOfElements`; without a connectivity `DataItem` a
//!   `Polyvertex` grid has zero cells and ParaView draws nothing (only the
//!   XDMF 2 reader generates `0..N` itself). The connectivity (`0..N`) is
//!   therefore stored in the HDF5 file as `/xdmf/connectivity`, 32-bit when
//!   N fits, else 64-bit.
//! * Its HDF5 controller reads no unsigned 64-bit type (a `UInt` /
//!   `Precision="8"` item is a fatal error there). The `id` item is therefore
//!   declared `Int` / `Precision="8"`: HDF5 converts the stored `u64` ids on
//!   reading, exactly for every id below 2^63.

use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

/// Where the sidecar of the packing at `h5_path` goes: the same path with the
/// extension replaced by `.xmf`.
pub fn sidecar_path(h5_path: &Path) -> PathBuf {
    h5_path.with_extension("xmf")
}

/// The element type of `/xdmf/connectivity` for `n` particles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Connectivity {
    /// `i32`, when every index fits.
    Int32,
    /// `i64` otherwise.
    Int64,
}

impl Connectivity {
    pub(super) fn for_count(n: u64) -> Self {
        if n <= i32::MAX as u64 + 1 {
            Connectivity::Int32
        } else {
            Connectivity::Int64
        }
    }

    fn precision(self) -> u8 {
        match self {
            Connectivity::Int32 => 4,
            Connectivity::Int64 => 8,
        }
    }
}

/// Escapes text for an XML element body or attribute value.
fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// The sidecar text for `n` particles stored in the HDF5 file named
/// `h5_name` (a bare file name, resolved by readers next to the `.xmf`).
pub(super) fn render(h5_name: &str, n: u64, connectivity: Connectivity) -> String {
    let file = xml_escape(h5_name);
    let item = |dims: &str, number_type: &str, precision: u8, dataset: &str| {
        format!(
            "<DataItem Dimensions=\"{dims}\" NumberType=\"{number_type}\" \
             Precision=\"{precision}\" Format=\"HDF\">{file}:{dataset}</DataItem>"
        )
    };
    let n_dims = n.to_string();
    let mut x = String::new();
    // `writeln!` into a String cannot fail.
    let _ = writeln!(x, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(x, "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>");
    let _ = writeln!(
        x,
        "<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">"
    );
    let _ = writeln!(x, "  <Domain>");
    let _ = writeln!(x, "    <Grid Name=\"packing\" GridType=\"Uniform\">");
    let _ = writeln!(
        x,
        "      <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{n}\" NodesPerElement=\"1\">"
    );
    let _ = writeln!(
        x,
        "        {}",
        item(
            &n_dims,
            "Int",
            connectivity.precision(),
            "/xdmf/connectivity"
        )
    );
    let _ = writeln!(x, "      </Topology>");
    let _ = writeln!(x, "      <Geometry GeometryType=\"XYZ\">");
    let _ = writeln!(
        x,
        "        {}",
        item(&format!("{n} 3"), "Float", 8, "/particles/position")
    );
    let _ = writeln!(x, "      </Geometry>");
    let _ = writeln!(
        x,
        "      <Attribute Name=\"radius\" AttributeType=\"Scalar\" Center=\"Node\">"
    );
    let _ = writeln!(
        x,
        "        {}",
        item(&n_dims, "Float", 8, "/particles/radius")
    );
    let _ = writeln!(x, "      </Attribute>");
    let _ = writeln!(
        x,
        "      <Attribute Name=\"id\" AttributeType=\"Scalar\" Center=\"Node\">"
    );
    let _ = writeln!(x, "        {}", item(&n_dims, "Int", 8, "/particles/id"));
    let _ = writeln!(x, "      </Attribute>");
    let _ = writeln!(x, "    </Grid>");
    let _ = writeln!(x, "  </Domain>");
    let _ = writeln!(x, "</Xdmf>");
    x
}

/// Writes `text` to `path` (created or truncated) and flushes it to disk.
pub(super) fn write_file(path: &Path, text: &str) -> io::Result<()> {
    let mut f = fs::File::create(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sidecar_replaces_the_extension() {
        assert_eq!(sidecar_path(Path::new("a/b.h5")), Path::new("a/b.xmf"));
        assert_eq!(sidecar_path(Path::new("b")), Path::new("b.xmf"));
        assert_eq!(sidecar_path(Path::new("x.y.hdf5")), Path::new("x.y.xmf"));
    }

    #[test]
    fn connectivity_width() {
        assert_eq!(Connectivity::for_count(0), Connectivity::Int32);
        assert_eq!(Connectivity::for_count(1 << 31), Connectivity::Int32);
        assert_eq!(Connectivity::for_count((1 << 31) + 1), Connectivity::Int64);
    }

    #[test]
    fn render_names_the_file_relatively_and_escapes_it() {
        let x = render("a&b.h5", 7, Connectivity::Int32);
        assert!(x.contains("Dimensions=\"7 3\""));
        assert!(x.contains(">a&amp;b.h5:/particles/position</DataItem>"));
        assert!(x.contains(">a&amp;b.h5:/xdmf/connectivity</DataItem>"));
        assert!(x.contains("NumberOfElements=\"7\""));
        assert!(x.contains("Version=\"3.0\""));
        assert!(!x.contains(">/"), "no absolute paths");
    }
}
