//! The password file libpq users keep (`~/.pgpass`, or `$PGPASSFILE`): lines
//! `host:port:database:username:password`, `*` matching anything, `\:` and
//! `\\` escaping; the first line that matches gives the password. As libpq
//! does, a file that others may read (any group or other permission bit) is
//! ignored.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

/// The password file to read: `$PGPASSFILE`, else `~/.pgpass`.
pub(crate) fn default_path() -> Option<PathBuf> {
    match std::env::var_os("PGPASSFILE") {
        Some(p) => Some(PathBuf::from(p)),
        None => std::env::var_os("HOME").map(|h| Path::new(&h).join(".pgpass")),
    }
}

/// Splits a line at its unescaped colons, unescaping `\:` and `\\`.
fn fields(line: &str) -> Vec<String> {
    let (mut out, mut field) = (Vec::new(), String::new());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        match c {
            '\\' => field.extend(chars.next()),
            ':' => out.push(std::mem::take(&mut field)),
            c => field.push(c),
        }
    }
    out.push(field);
    out
}

/// The password `file` gives `user` on `host:port/database`, if it is
/// private to its owner and a line matches.
pub(crate) fn lookup(
    file: &Path,
    host: &str,
    port: u16,
    database: &str,
    user: &str,
) -> Option<String> {
    let meta = std::fs::metadata(file).ok()?;
    if !meta.is_file() || meta.permissions().mode() & 0o077 != 0 {
        return None;
    }
    let text = std::fs::read_to_string(file).ok()?;
    let port = port.to_string();
    text.lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .map(fields)
        .find(|f| {
            f.len() == 5
                && [host, port.as_str(), database, user]
                    .iter()
                    .zip(f)
                    .all(|(want, got)| got == "*" || got == want)
        })
        .map(|mut f| f.swap_remove(4))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_matching_line_of_a_private_file_gives_the_password() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("pgpass");
        std::fs::write(
            &file,
            "# comment\n\
             other:5432:*:ann:wrong\n\
             127.0.0.1:5433:calib:ann:first\\:pw\n\
             *:*:*:ann:fallback\\\\x\n",
        )
        .unwrap();
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(
            lookup(&file, "127.0.0.1", 5433, "calib", "ann").as_deref(),
            Some("first:pw")
        );
        assert_eq!(
            lookup(&file, "db.lab", 5432, "x", "ann").as_deref(),
            Some("fallback\\x")
        );
        assert_eq!(lookup(&file, "db.lab", 5432, "x", "bob"), None);
        // Readable by others: ignored, as libpq ignores it.
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert_eq!(lookup(&file, "127.0.0.1", 5433, "calib", "ann"), None);
        assert_eq!(lookup(&dir.path().join("absent"), "h", 1, "d", "u"), None);
    }
}
