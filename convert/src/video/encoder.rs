//! One MP4 being encoded: an `ffmpeg` process fed raw RGB frames through a pipe by a thread of
//! its own, so encoding runs beside the rest of the export (reading, resizing, statistics,
//! parquet). The file is written under a `.partial` name and renamed once ffmpeg has finished
//! and the frames it holds have been counted, so a reader never sees half a video.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;

use crate::video::codec::{self, VideoOptions};
use crate::video::probe;
use crate::ConvertError;

/// Frames queued for the encoder at most (the pipe then pushes back on the export).
const QUEUED_FRAMES: usize = 16;
/// The end of ffmpeg's messages kept for an error.
const STDERR_TAIL: usize = 4096;

/// An MP4 being encoded.
pub struct VideoEncoder {
    path: PathBuf,
    partial: PathBuf,
    frame_bytes: usize,
    frames: u64,
    tx: Option<SyncSender<Vec<u8>>>,
    feeder: Option<JoinHandle<std::io::Result<()>>>,
    stderr: Option<JoinHandle<String>>,
    child: Option<Child>,
}

impl VideoEncoder {
    /// Starts encoding `width`×`height` RGB frames at `fps` into `path`.
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        fps: u32,
        opts: &VideoOptions,
    ) -> Result<Self, ConvertError> {
        opts.validate(width, height)?;
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| ConvertError::io(d, e))?;
        }
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        let mut child = Command::new(codec::program("ffmpeg"))
            .args(["-hide_banner", "-nostdin", "-loglevel", "error", "-y"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}")])
            .args(["-framerate", &fps.to_string(), "-i", "pipe:0"])
            .args(opts.ffmpeg_args(fps))
            .args(["-an", "-f", "mp4"])
            .arg(&partial)
            // SVT-AV1 prints its configuration unless told to report errors only.
            .env("SVT_LOG", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| codec::missing("ffmpeg", &e))?;
        let mut stdin = child.stdin.take().expect("piped");
        let mut err = child.stderr.take().expect("piped");
        let stderr = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            let cut = s.len().saturating_sub(STDERR_TAIL);
            let cut = (cut..s.len()).find(|&i| s.is_char_boundary(i)).unwrap_or(0);
            s[cut..].trim().to_string()
        });
        let (tx, rx) = sync_channel::<Vec<u8>>(QUEUED_FRAMES);
        let feeder = std::thread::spawn(move || -> std::io::Result<()> {
            for frame in rx {
                stdin.write_all(&frame)?;
            }
            stdin.flush()
        });
        Ok(VideoEncoder {
            path: path.to_path_buf(),
            partial,
            frame_bytes: width * height * 3,
            frames: 0,
            tx: Some(tx),
            feeder: Some(feeder),
            stderr: Some(stderr),
            child: Some(child),
        })
    }

    /// The file this encoder writes (once finished).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The name it is written under until finished.
    pub fn partial_path(&self) -> &Path {
        &self.partial
    }

    /// Frames pushed so far: the next frame's number, so an episode starting now starts at
    /// `frames() / fps` seconds.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes ffmpeg has written so far (for rolling over to a new file).
    pub fn bytes_written(&self) -> u64 {
        std::fs::metadata(&self.partial).map_or(0, |m| m.len())
    }

    /// Queues one RGB frame (`width × height × 3` bytes, rows top to bottom).
    pub fn push(&mut self, rgb: Vec<u8>) -> Result<(), ConvertError> {
        if rgb.len() != self.frame_bytes {
            return Err(ConvertError::video(
                &self.path,
                format!(
                    "a frame of {} bytes, not the {} this stream's size takes",
                    rgb.len(),
                    self.frame_bytes
                ),
            ));
        }
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(rgb).is_ok());
        if !sent {
            // The feeder stopped: ffmpeg exited. Its message says why.
            return Err(self.failure("ffmpeg stopped taking frames"));
        }
        self.frames += 1;
        Ok(())
    }

    /// Ends the stream, waits for ffmpeg, checks the file holds every frame pushed, and moves
    /// it to its name. Returns the path.
    pub fn finish(mut self) -> Result<PathBuf, ConvertError> {
        drop(self.tx.take());
        let fed = self.feeder.take().map(|f| f.join());
        let status = self.child.take().map(|mut c| c.wait());
        let message = self.stderr_text();
        let status = status
            .expect("a running encoder has a child")
            .map_err(|e| ConvertError::video(&self.path, format!("waiting for ffmpeg: {e}")))?;
        if !status.success() {
            let _ = std::fs::remove_file(&self.partial);
            return Err(ConvertError::video(
                &self.path,
                format!("ffmpeg failed ({status}): {message}"),
            ));
        }
        match fed {
            Some(Ok(Ok(()))) => {}
            Some(Ok(Err(e))) => {
                let _ = std::fs::remove_file(&self.partial);
                return Err(ConvertError::video(
                    &self.path,
                    format!("feeding ffmpeg: {e}; {message}"),
                ));
            }
            _ => {
                let _ = std::fs::remove_file(&self.partial);
                return Err(ConvertError::video(&self.path, "the frame feeder panicked"));
            }
        }
        let info = probe::probe(&self.partial)?;
        if info.frames != self.frames {
            let _ = std::fs::remove_file(&self.partial);
            return Err(ConvertError::video(
                &self.path,
                format!(
                    "ffmpeg wrote {} frames of the {} given",
                    info.frames, self.frames
                ),
            ));
        }
        std::fs::rename(&self.partial, &self.path).map_err(|e| ConvertError::io(&self.path, e))?;
        Ok(self.path.clone())
    }

    fn stderr_text(&mut self) -> String {
        self.stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
    }

    /// The error for an encoder that died: ffmpeg's exit status and message.
    fn failure(&mut self, what: &str) -> ConvertError {
        drop(self.tx.take());
        let status = self.child.take().and_then(|mut c| c.wait().ok());
        if let Some(f) = self.feeder.take() {
            let _ = f.join();
        }
        let message = self.stderr_text();
        let _ = std::fs::remove_file(&self.partial);
        ConvertError::video(
            &self.path,
            format!(
                "{what} ({}): {message}",
                status.map_or("not started".to_string(), |s| s.to_string())
            ),
        )
    }
}

impl Drop for VideoEncoder {
    /// An encoder dropped unfinished (the export failed) stops ffmpeg and removes its file.
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
            let _ = std::fs::remove_file(&self.partial);
        }
        if let Some(f) = self.feeder.take() {
            let _ = f.join();
        }
    }
}
