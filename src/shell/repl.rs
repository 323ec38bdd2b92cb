//! The REPL's terminal side: rustyline editing, history and completion; piped scripts; the
//! file effects the session asks for.

use ocp::repl::{Assembler, COMMANDS, Effect, Line, Reply, Session};
use std::io::{BufRead, IsTerminal};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Completion of keywords, commands and the names in scope.
struct Helper {
    words: Vec<String>,
}

impl rustyline::completion::Completer for Helper {
    type Candidate = String;

    fn complete(
        &self,
        line: &str,
        pos: usize,
        _: &rustyline::Context<'_>,
    ) -> rustyline::Result<(usize, Vec<String>)> {
        let start =
            line[..pos].rfind(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).map_or(0, |i| i + 1);
        let word = &line[start..pos];
        let hits = self.words.iter().filter(|w| w.starts_with(word) && !word.is_empty()).cloned().collect();
        Ok((start, hits))
    }
}

impl rustyline::hint::Hinter for Helper {
    type Hint = String;
}
impl rustyline::highlight::Highlighter for Helper {}
impl rustyline::validate::Validator for Helper {}
impl rustyline::Helper for Helper {}

fn completion_words(session: &Session) -> Vec<String> {
    let mut words: Vec<String> = ocp::syntax::KEYWORDS.iter().map(|s| s.to_string()).collect();
    words.extend(COMMANDS.iter().filter(|(c, _)| c.starts_with(':')).map(|(c, _)| c.to_string()));
    words
        .extend(["diff", "simplify", "expand", "subs", "sin", "cos", "exp", "log", "sqrt"].map(String::from));
    words.extend(session.names());
    words
}

/// Evaluates one input and carries out its effect. Nothing typed may end the session: a
/// bug in a command is reported, not fatal.
fn eval(session: &mut Session, input: &str) -> Reply {
    let reply = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| session.eval(input)))
        .unwrap_or_else(|_| Reply {
            text: "internal error (please report this input)".into(),
            failed: true,
            ..Reply::default()
        });
    perform(session, reply)
}

pub fn perform(session: &mut Session, mut reply: Reply) -> Reply {
    match reply.effect.take() {
        None => reply,
        Some(Effect::Write { path, contents, done }) => match std::fs::write(&path, contents) {
            Ok(()) => Reply { text: done, ..reply },
            Err(e) => Reply { text: format!("cannot write {path}: {e}"), failed: true, ..reply },
        },
        Some(Effect::Read { path }) => match std::fs::read(&path) {
            Ok(bytes) => session.loaded(&path, &bytes),
            Err(e) => Reply { text: format!("cannot read {path}: {e}"), failed: true, ..reply },
        },
    }
}

fn print(reply: &Reply) {
    if !reply.text.is_empty() {
        println!("{}", reply.text);
    }
}

pub fn run(file: Option<&Path>) -> ExitCode {
    let mut session = Session::new();
    if let Some(f) = file {
        let reply = eval(&mut session, &format!(":load {}", f.display()));
        if reply.failed {
            eprintln!("{}", reply.text);
            return ExitCode::from(super::FAILED);
        }
    }
    if std::io::stdin().is_terminal() { terminal(session) } else { script(session) }
}

/// A script on standard input: no prompts, no echo; exit status 1 if any input failed,
/// including a line that is not UTF-8 (reported with its number, then skipped) and a
/// statement left unfinished at the end.
fn script(mut session: Session) -> ExitCode {
    let mut failed = false;
    let mut lines = Assembler::new();
    let run = |session: &mut Session, input: &str, failed: &mut bool| -> bool {
        let reply = eval(session, input);
        print(&reply);
        *failed |= reply.failed;
        reply.quit
    };
    for (number, bytes) in std::io::stdin().lock().split(b'\n').enumerate() {
        let Ok(mut bytes) = bytes else {
            println!("error: cannot read standard input");
            return ExitCode::from(super::USAGE);
        };
        if bytes.last() == Some(&b'\r') {
            bytes.pop();
        }
        let Ok(line) = String::from_utf8(bytes) else {
            println!("error: line {} is not valid UTF-8; it was skipped", number + 1);
            failed = true;
            continue;
        };
        let quit = match lines.push(&line) {
            Line::More => false,
            Line::Input(input) => run(&mut session, &input, &mut failed),
            Line::Cut { unfinished, command } => {
                print(&unfinished);
                failed = true;
                run(&mut session, &command, &mut failed)
            }
        };
        if quit {
            return exit(failed);
        }
    }
    if let Some(unfinished) = lines.finish() {
        print(&unfinished);
        failed = true;
    }
    exit(failed)
}

fn exit(failed: bool) -> ExitCode {
    if failed { ExitCode::from(super::FAILED) } else { ExitCode::SUCCESS }
}

fn terminal(mut session: Session) -> ExitCode {
    let Ok(mut editor) = rustyline::Editor::<Helper, rustyline::history::DefaultHistory>::new() else {
        eprintln!("error: cannot open the terminal");
        return ExitCode::from(super::USAGE);
    };
    let history = std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".ocp_history"));
    if let Some(h) = &history {
        let _ = editor.load_history(h);
    }
    println!("ocp {} — :help for commands, :quit to leave", env!("CARGO_PKG_VERSION"));
    let mut lines = Assembler::new();
    let mut entry = String::new();
    loop {
        editor.set_helper(Some(Helper { words: completion_words(&session) }));
        let prompt = if lines.is_pending() { "...> " } else { "ocp> " };
        let line = match editor.readline(prompt) {
            Ok(l) => l,
            Err(_) => break,
        };
        if !entry.is_empty() {
            entry.push('\n');
        }
        entry.push_str(&line);
        let input = match lines.push(&line) {
            Line::More => continue,
            Line::Input(input) => input,
            Line::Cut { unfinished, command } => {
                print(&unfinished);
                command
            }
        };
        let _ = editor.add_history_entry(std::mem::take(&mut entry).as_str());
        let reply = eval(&mut session, &input);
        print(&reply);
        if reply.quit {
            break;
        }
    }
    if let Some(unfinished) = lines.finish() {
        print(&unfinished);
    }
    if let Some(h) = &history {
        let _ = editor.save_history(h);
    }
    ExitCode::SUCCESS
}
