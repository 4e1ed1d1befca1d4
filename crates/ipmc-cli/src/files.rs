//! Outputs written so that a failed or interrupted run leaves the user's files as they were:
//! temporary files renamed into place when complete, removed on Ctrl-C; checks of output paths
//! before any work.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::CliError;

/// The temporary files of outputs being written: removed if the run is interrupted.
static PENDING: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    PENDING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Removes every temporary file of an output being written (on Ctrl-C).
pub(crate) fn remove_pending() {
    for tmp in pending().drain(..) {
        let _ = std::fs::remove_file(tmp);
    }
}

/// Registers a temporary file for removal on Ctrl-C (`remove`: unregisters it).
pub(crate) fn pending_temporary(path: &Path, remove: bool) {
    let mut p = pending();
    if remove {
        p.retain(|q| q != path);
    } else {
        p.push(path.to_path_buf());
    }
}

/// An output: standard output, or a file written beside its target and renamed over it by
/// [`Out::finish`] (dropped unfinished, on an error, it leaves the target as it was).
pub(crate) enum Out {
    Stdout(std::io::BufWriter<std::io::StdoutLock<'static>>),
    File(ipmc::vision::atomic::AtomicFile),
}

impl Write for Out {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Out::Stdout(w) => w.write(buf),
            Out::File(f) => f.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Out::Stdout(w) => w.flush(),
            Out::File(f) => f.flush(),
        }
    }
}

impl Out {
    /// Flushes standard output, or renames the finished file into place.
    pub(crate) fn finish(self) -> Result<(), CliError> {
        match self {
            Out::Stdout(mut w) => w.flush().map_err(|e| CliError::io("standard output", e)),
            Out::File(f) => {
                let tmp = f.temporary_path().to_path_buf();
                let result = f.commit().map_err(CliError::from);
                pending().retain(|p| *p != tmp);
                result
            }
        }
    }
}

/// Writes `fig` as `stem.png` and `stem.svg`, each drawn beside its target and renamed into
/// place only when both are drawn (a failed or interrupted run leaves the old pair).
pub(crate) fn write_figure(fig: &ipmc_paper::figure::Figure, stem: &Path) -> Result<(), CliError> {
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let tmp = |p: &Path, ext: &str| {
        let name = p
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        p.with_file_name(format!(".{name}.{}.tmp.{ext}", std::process::id()))
    };
    let (png_tmp, svg_tmp) = (tmp(&png, "png"), tmp(&svg, "svg"));
    pending_temporary(&png_tmp, false);
    pending_temporary(&svg_tmp, false);
    let drawn = fig
        .write_png(&png_tmp)
        .and_then(|()| fig.write_svg(&svg_tmp))
        .map_err(|e| CliError::Message(e.to_string()))
        .and_then(|()| {
            std::fs::rename(&png_tmp, &png)
                .map_err(|e| CliError::io(png.display().to_string(), e))?;
            std::fs::rename(&svg_tmp, &svg).map_err(|e| CliError::io(svg.display().to_string(), e))
        });
    if drawn.is_err() {
        let _ = std::fs::remove_file(&png_tmp);
        let _ = std::fs::remove_file(&svg_tmp);
    }
    pending_temporary(&png_tmp, true);
    pending_temporary(&svg_tmp, true);
    drawn
}

/// Opens `path` (`-`: standard output) for writing; a file appears only on [`Out::finish`].
pub(crate) fn open_out(path: &Path) -> Result<Out, CliError> {
    if path == Path::new("-") {
        return Ok(Out::Stdout(std::io::BufWriter::new(
            std::io::stdout().lock(),
        )));
    }
    let file = ipmc::vision::atomic::AtomicFile::create(path)?;
    pending().push(file.temporary_path().to_path_buf());
    Ok(Out::File(file))
}

/// Checks, before any work, that `path` (`-` passes) can be written as a file: its directory
/// exists and it is not a directory itself.
pub(crate) fn check_out_path(flag: &str, path: &Path) -> Result<(), CliError> {
    if path == Path::new("-") {
        return Ok(());
    }
    if path.is_dir() {
        return Err(CliError::Message(format!(
            "{flag} {}: is a directory, not a file",
            path.display()
        )));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(CliError::Message(format!(
            "{flag} {}: directory {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    Ok(())
}

/// Whether `a` and `b` are the same existing file (the same device and inode; canonical paths
/// where inodes are not available).
pub(crate) fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let _ = (&ma, &mb);
        ma.dev() == mb.dev() && ma.ino() == mb.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (ma, mb);
        matches!(
            (std::fs::canonicalize(a), std::fs::canonicalize(b)),
            (Ok(x), Ok(y)) if x == y
        )
    }
}

/// Refuses an output `out` (given as `out_flag`) that is one of the `inputs` (flag, path),
/// so that a run never overwrites what it reads.
pub(crate) fn refuse_input_as_output(
    out_flag: &str,
    out: &Path,
    inputs: &[(&str, Option<&Path>)],
) -> Result<(), CliError> {
    if out == Path::new("-") {
        return Ok(());
    }
    for (flag, input) in inputs {
        if let Some(input) = input
            && same_file(out, input)
        {
            return Err(CliError::Message(format!(
                "{out_flag} {} is the {flag} input: choose another output path",
                out.display()
            )));
        }
    }
    Ok(())
}

/// Refuses `--json` with `--out -`: both would write to standard output.
pub(crate) fn refuse_json_with_stdout(json: bool, out: Option<&Path>) -> Result<(), CliError> {
    if json && out == Some(Path::new("-")) {
        return Err(CliError::Message(
            "--json and --out - both want stdout: write the CSV to a file".into(),
        ));
    }
    Ok(())
}

/// Whether `path` has one of the image extensions frame directories are read by.
pub(crate) fn is_image_path(path: &Path) -> bool {
    path.extension().is_some_and(|e| {
        ipmc::vision::source::IMAGE_EXTENSIONS
            .iter()
            .any(|k| e.eq_ignore_ascii_case(k))
    })
}

pub(crate) fn io(path: &Path) -> impl Fn(std::io::Error) -> CliError + '_ {
    move |e| CliError::io(path.display().to_string(), e)
}
