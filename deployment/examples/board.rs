//! One fact of a board of `deployment::boards`, for builds outside cargo (the C firmware's
//! Makefile): `memory-x` (the linker's MEMORY block), `boot-buffer` (bytes of the PIL boot
//! frame's buffer), `triple` (the Rust target) or `rustc-cpu` (`-C target-cpu`).
//!
//! ```sh
//! cargo run -q -p deployment --example board -- memory-x netduinoplus2 > memory.x
//! ```

use deployment::boards;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [fact, machine] = &args[..] else {
        eprintln!("usage: board memory-x|boot-buffer|triple|rustc-cpu <machine>");
        std::process::exit(2);
    };
    let Some(board) = boards::find(machine) else {
        eprintln!("board: unknown machine `{machine}`");
        std::process::exit(2);
    };
    match fact.as_str() {
        "memory-x" => print!("{}", board.memory_x()),
        "boot-buffer" => println!("{}", board.boot_buffer),
        "triple" => println!("{}", board.triple),
        "rustc-cpu" => println!("{}", board.rustc_cpu),
        other => {
            eprintln!("board: unknown fact `{other}`");
            std::process::exit(2);
        }
    }
}
