//! The layout of a `torch.save` file checked against the file itself, before burn-store reads
//! it.
//!
//! burn-store's reader trusts what a checkpoint says: it ignores strides and the legacy format's
//! per-storage element counts, pads a storage shorter than its tensor with zeros, and allocates
//! whatever count a storage header claims. So a cut, relabelled or edited file loads as wrong
//! weights with exit 0, or aborts. This module reads the same pickles with a small pickle
//! machine of its own (protocol 2-4 opcodes, as `torch.save` writes them; lengths checked
//! against the bytes left before anything is allocated; nesting bounded), collects every
//! tensor (`_rebuild_tensor_v2(storage, offset, size, stride, ...)`) and every storage
//! (`('storage', type, key, location, numel)`), and checks them against the bytes on disk:
//!
//! - legacy format (PyTorch < 1.6: four pickles, the sorted storage keys, then per storage an
//!   8-byte element count and its data): each storage's count is the one its persistent id
//!   gives, the storages fill the file exactly (no byte missing, none left over), and the
//!   system-info pickle says little-endian;
//! - zip format: each storage is an entry `data/KEY` of exactly `numel x element size` bytes
//!   whose CRC-32 checks;
//! - both: a tensor's dtype is its storage's, its strides are the contiguous ones (the reader
//!   reads it as contiguous), and `offset + numel` fits its storage.
//!
//! Anything else is an error naming the file, the tensor and what is wrong.

use std::{
    cell::RefCell,
    collections::{BTreeMap, HashMap},
    io::Read,
    path::Path,
    rc::Rc,
};

use super::fail;
use crate::error::{CbwError, Result};

/// The magic number that opens a legacy-format file (`torch.serialization.MAGIC_NUMBER`).
const LEGACY_MAGIC: u128 = 0x1950a86a20f9469cfc6c;
/// Deepest nesting of tuples, lists and dicts taken (a state dict nests 3-4 deep). Deeper is
/// refused: dropping a value nested a million deep would overflow the stack.
const MAX_DEPTH: u32 = 256;
/// Most values on the pickle machine's stack or in its memo (a ResNet-50 state dict: ~5000).
const MAX_VALUES: usize = 1 << 22;
/// Largest `data.pkl` read from a zip-format file (ResNet-50's is about 60 KB).
const MAX_ZIP_PICKLE: u64 = 256 << 20;

/// A value on the pickle machine's stack.
#[derive(Clone, Debug)]
enum Value {
    None,
    Bool(bool),
    Int(i64),
    /// An integer wider than 64 bits (the legacy magic number), little-endian two's complement.
    BigInt(u128),
    Float,
    Str(Rc<str>),
    Bytes,
    Global(Rc<str>, Rc<str>),
    Tuple(Rc<Seq>),
    /// A list's items. Lists and dicts hold only flat values (a container put into one is kept
    /// as [`Value::Object`]): what the check reads from them is text and numbers, and so they
    /// never nest, never form cycles and grow in place.
    List(Rc<RefCell<Vec<Value>>>),
    /// A dict's items as key, value, key, value, ... (flat, as lists).
    Dict(Rc<RefCell<Vec<Value>>>),
    /// The result of a persistent load of a storage: its key.
    Storage(Rc<str>),
    /// A tensor, by its index in [`Layout::tensors`].
    Tensor(usize),
    /// Anything else (an object built by a class or a function the check does not model).
    Object,
    Mark,
}

/// The items of a tuple and how deep they nest.
#[derive(Debug, Default)]
struct Seq {
    items: Vec<Value>,
    depth: u32,
}

impl Value {
    fn depth(&self) -> u32 {
        match self {
            Value::Tuple(s) => s.depth,
            Value::List(_) | Value::Dict(_) => 1,
            _ => 0,
        }
    }
}

/// A storage as its persistent id describes it.
#[derive(Debug, Clone)]
struct Storage {
    type_name: String,
    element_size: u64,
    numel: u64,
}

/// A tensor as its rebuild call describes it.
#[derive(Debug, Clone)]
struct Tensor {
    /// The dict key it sits under (its state-dict name), when it is a dict value.
    name: Option<String>,
    storage: String,
    offset: i64,
    size: Vec<i64>,
    stride: Vec<i64>,
}

/// Every storage and tensor one pickle refers to.
#[derive(Debug, Default)]
struct Layout {
    storages: BTreeMap<String, Storage>,
    tensors: Vec<Tensor>,
}

/// The bytes of each storage element, by the storage class's name (`torch.FloatStorage`, ...).
fn element_size(type_name: &str) -> Option<u64> {
    Some(match type_name {
        "DoubleStorage" | "LongStorage" | "ComplexFloatStorage" => 8,
        "FloatStorage" | "IntStorage" => 4,
        "HalfStorage" | "BFloat16Storage" | "ShortStorage" => 2,
        "CharStorage" | "ByteStorage" | "BoolStorage" | "UntypedStorage" | "QInt8Storage"
        | "QUInt8Storage" => 1,
        "ComplexDoubleStorage" => 16,
        _ => return None,
    })
}

/// A byte source with its end known, so no length read from it is trusted beyond that end.
struct Source<R> {
    inner: R,
    pos: u64,
    end: u64,
}

impl<R: Read> Source<R> {
    fn bytes(&mut self, n: u64) -> std::result::Result<Vec<u8>, String> {
        if n > self.end - self.pos {
            return Err(format!(
                "byte {}: a length of {n} runs past the end of the file ({} bytes left)",
                self.pos,
                self.end - self.pos
            ));
        }
        let mut v = vec![0u8; n as usize];
        self.inner
            .read_exact(&mut v)
            .map_err(|e| format!("byte {}: {e}", self.pos))?;
        self.pos += n;
        Ok(v)
    }

    fn array<const N: usize>(&mut self) -> std::result::Result<[u8; N], String> {
        let v = self.bytes(N as u64)?;
        let mut a = [0u8; N];
        a.copy_from_slice(&v);
        Ok(a)
    }

    fn u8(&mut self) -> std::result::Result<u8, String> {
        Ok(self.array::<1>()?[0])
    }

    fn u32(&mut self) -> std::result::Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    fn line(&mut self) -> std::result::Result<String, String> {
        let mut s = Vec::new();
        loop {
            match self.u8()? {
                b'\n' => break,
                b => s.push(b),
            }
            if s.len() > 4096 {
                return Err(format!(
                    "byte {}: a text argument over 4096 bytes",
                    self.pos
                ));
            }
        }
        String::from_utf8(s).map_err(|_| format!("byte {}: text that is not UTF-8", self.pos))
    }

    fn text(&mut self, n: u64) -> std::result::Result<Rc<str>, String> {
        let at = self.pos;
        String::from_utf8(self.bytes(n)?)
            .map(Rc::from)
            .map_err(|_| format!("byte {at}: a string that is not UTF-8"))
    }
}

/// The machine's state: its stack, its memo and what it has seen.
#[derive(Default)]
struct Machine {
    stack: Vec<Value>,
    memo: HashMap<u32, Value>,
    layout: Layout,
}

impl Machine {
    fn pop(&mut self) -> std::result::Result<Value, String> {
        match self.stack.pop() {
            Some(Value::Mark) | None => Err("an opcode found too few values on the stack".into()),
            Some(v) => Ok(v),
        }
    }

    /// The values above the topmost mark, the mark removed.
    fn pop_mark(&mut self) -> std::result::Result<Vec<Value>, String> {
        let at = self
            .stack
            .iter()
            .rposition(|v| matches!(v, Value::Mark))
            .ok_or("an opcode found no mark on the stack")?;
        let items = self.stack.split_off(at + 1);
        self.stack.pop();
        Ok(items)
    }

    fn seq(items: Vec<Value>) -> std::result::Result<Rc<Seq>, String> {
        let depth = 1 + items.iter().map(Value::depth).max().unwrap_or(0);
        if depth > MAX_DEPTH {
            return Err(format!("values nested over {MAX_DEPTH} deep"));
        }
        Ok(Rc::new(Seq { items, depth }))
    }

    fn push_tuple(&mut self, items: Vec<Value>) -> std::result::Result<(), String> {
        let seq = Self::seq(items)?;
        self.stack.push(Value::Tuple(seq));
        Ok(())
    }

    /// Appends to the list or dict under the top `items` (APPEND(S), SETITEM(S)).
    fn extend(&mut self, items: Vec<Value>) -> std::result::Result<(), String> {
        let target = self.stack.last().ok_or("items added to an empty stack")?;
        let items = items.into_iter().map(flat);
        match target {
            Value::List(l) => l.borrow_mut().extend(items),
            Value::Dict(d) => {
                let items: Vec<Value> = items.collect();
                if !items.len().is_multiple_of(2) {
                    return Err("SETITEMS with a key and no value".into());
                }
                let d = d.clone();
                self.name_tensors(&items);
                d.borrow_mut().extend(items);
            }
            // Items added to an object the check does not model (a module's `_modules`, ...).
            Value::Object => {}
            other => return Err(format!("items added to a {other:?}")),
        }
        Ok(())
    }

    /// Records the dict key each tensor value of `pairs` sits under.
    fn name_tensors(&mut self, pairs: &[Value]) {
        for kv in pairs.chunks(2) {
            if let [Value::Str(k), Value::Tensor(i)] = kv {
                if let Some(t) = self.layout.tensors.get_mut(*i).filter(|t| t.name.is_none()) {
                    t.name = Some(k.to_string());
                }
            }
        }
    }

    fn persistent_load(&mut self, pid: Value) -> std::result::Result<Value, String> {
        let Value::Tuple(t) = pid else {
            return Err(format!("a persistent id that is not a tuple: {pid:?}"));
        };
        let items = &t.items;
        let is_storage = matches!(items.first(), Some(Value::Str(s)) if &**s == "storage");
        if !is_storage || items.len() < 5 {
            return Err(
                "a persistent id that is not ('storage', type, key, location, numel)".into(),
            );
        }
        let type_name = match &items[1] {
            Value::Global(_, name) | Value::Str(name) => name.to_string(),
            other => return Err(format!("a storage type that is not a class: {other:?}")),
        };
        let key = match &items[2] {
            Value::Str(k) => k.clone(),
            other => return Err(format!("a storage key that is not text: {other:?}")),
        };
        let numel = match &items[4] {
            Value::Int(n) if *n >= 0 => *n as u64,
            other => return Err(format!("storage `{key}`: an element count of {other:?}")),
        };
        if items.len() > 5 && !matches!(items[5], Value::None) {
            return Err(format!(
                "storage `{key}` is a view into another storage (legacy view metadata), which is \
                 not read"
            ));
        }
        let element_size = element_size(&type_name)
            .ok_or_else(|| format!("storage `{key}` has the unknown type `{type_name}`"))?;
        let storage = Storage {
            type_name,
            element_size,
            numel,
        };
        if let Some(seen) = self.layout.storages.get(&*key) {
            if seen.type_name != storage.type_name || seen.numel != storage.numel {
                return Err(format!(
                    "storage `{key}` is described twice, differently ({} x {} and {} x {})",
                    seen.type_name, seen.numel, storage.type_name, storage.numel
                ));
            }
        }
        self.layout.storages.insert(key.to_string(), storage);
        Ok(Value::Storage(key))
    }

    /// `callable(*args)` for the callables torch.save writes; anything else is an opaque object.
    fn reduce(&mut self, callable: Value, args: Value) -> std::result::Result<Value, String> {
        let Value::Global(module, name) = &callable else {
            return Ok(Value::Object);
        };
        let Value::Tuple(args) = args else {
            return Ok(Value::Object);
        };
        match (&**module, &**name) {
            ("torch._utils", "_rebuild_tensor_v2" | "_rebuild_tensor") => self.tensor(&args.items),
            ("torch._tensor", "_rebuild_from_type_v2") => match args.items.as_slice() {
                [Value::Global(m, n), _, Value::Tuple(inner), ..]
                    if &**m == "torch._utils" && &**n == "_rebuild_tensor_v2" =>
                {
                    self.tensor(&inner.items)
                }
                _ => Ok(Value::Object),
            },
            ("torch._utils", "_rebuild_parameter") => {
                Ok(args.items.first().cloned().unwrap_or(Value::Object))
            }
            ("collections", "OrderedDict") => Ok(Value::Dict(Rc::default())),
            _ => Ok(Value::Object),
        }
    }

    fn tensor(&mut self, args: &[Value]) -> std::result::Result<Value, String> {
        let ints = |v: &Value, what: &str| -> std::result::Result<Vec<i64>, String> {
            match v {
                Value::Tuple(t) => t
                    .items
                    .iter()
                    .map(|x| match x {
                        Value::Int(i) => Ok(*i),
                        other => Err(format!(
                            "a tensor {what} entry that is not an integer: {other:?}"
                        )),
                    })
                    .collect(),
                other => Err(format!("a tensor {what} that is not a tuple: {other:?}")),
            }
        };
        let [Value::Storage(storage), offset, size, stride, ..] = args else {
            return Err(
                "a tensor rebuilt from something that is not (storage, offset, size, stride)"
                    .into(),
            );
        };
        let Value::Int(offset) = offset else {
            return Err(format!(
                "a tensor storage offset that is not an integer: {offset:?}"
            ));
        };
        let tensor = Tensor {
            name: None,
            storage: storage.to_string(),
            offset: *offset,
            size: ints(size, "size")?,
            stride: ints(stride, "stride")?,
        };
        self.layout.tensors.push(tensor);
        Ok(Value::Tensor(self.layout.tensors.len() - 1))
    }

    /// Runs one pickle (up to its STOP) and returns its value.
    fn run<R: Read>(&mut self, src: &mut Source<R>) -> std::result::Result<Value, String> {
        self.stack.clear();
        self.memo.clear();
        loop {
            let at = src.pos;
            let op = src.u8()?;
            let err = |m: String| format!("byte {at} (opcode 0x{op:02x}): {m}");
            self.step(op, src).map_err(err)?;
            if op == b'.' {
                return self.pop().map_err(err);
            }
            if self.stack.len() > MAX_VALUES || self.memo.len() > MAX_VALUES {
                return Err(format!(
                    "byte {at}: over {MAX_VALUES} values on the pickle stack or in its memo"
                ));
            }
        }
    }

    fn step<R: Read>(&mut self, op: u8, src: &mut Source<R>) -> std::result::Result<(), String> {
        let memo_put = |m: &mut Machine, idx: u32| -> std::result::Result<(), String> {
            let top = m
                .stack
                .last()
                .ok_or("a memo put on an empty stack")?
                .clone();
            m.memo.insert(idx, top);
            Ok(())
        };
        match op {
            0x80 => {
                src.u8()?; // PROTO n
            }
            0x95 => {
                src.array::<8>()?; // FRAME: a length hint
            }
            b'.' => {} // STOP: handled by the caller
            b'}' => self.stack.push(Value::Dict(Rc::default())),
            b']' => self.stack.push(Value::List(Rc::default())),
            b')' => self.stack.push(Value::Tuple(Rc::default())),
            b'N' => self.stack.push(Value::None),
            0x88 => self.stack.push(Value::Bool(true)),
            0x89 => self.stack.push(Value::Bool(false)),
            b'(' => self.stack.push(Value::Mark),
            b'q' => {
                let i = src.u8()? as u32;
                memo_put(self, i)?;
            }
            b'r' => {
                let i = src.u32()?;
                memo_put(self, i)?;
            }
            0x94 => {
                let i = self.memo.len() as u32;
                memo_put(self, i)?;
            }
            b'h' | b'j' => {
                let i = if op == b'h' {
                    src.u8()? as u32
                } else {
                    src.u32()?
                };
                let v = self
                    .memo
                    .get(&i)
                    .ok_or(format!("memo entry {i} was never set"))?;
                self.stack.push(v.clone());
            }
            b'X' => {
                let n = src.u32()? as u64;
                let s = src.text(n)?;
                self.stack.push(Value::Str(s));
            }
            0x8c => {
                let n = src.u8()? as u64;
                let s = src.text(n)?;
                self.stack.push(Value::Str(s));
            }
            b'U' | b'C' => {
                let n = src.u8()? as u64;
                src.bytes(n)?;
                self.stack.push(Value::Bytes);
            }
            b'T' | b'B' => {
                let n = src.u32()? as u64;
                src.bytes(n)?;
                self.stack.push(Value::Bytes);
            }
            0x8e => {
                let n = u64::from_le_bytes(src.array()?);
                src.bytes(n)?;
                self.stack.push(Value::Bytes);
            }
            b'c' => {
                let module = src.line()?;
                let name = src.line()?;
                self.stack.push(Value::Global(module.into(), name.into()));
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                match (module, name) {
                    (Value::Str(m), Value::Str(n)) => self.stack.push(Value::Global(m, n)),
                    _ => return Err("STACK_GLOBAL of values that are not text".into()),
                }
            }
            b'J' => {
                let v = i32::from_le_bytes(src.array()?);
                self.stack.push(Value::Int(v as i64));
            }
            b'K' => {
                let v = src.u8()?;
                self.stack.push(Value::Int(v as i64));
            }
            b'M' => {
                let v = u16::from_le_bytes(src.array()?);
                self.stack.push(Value::Int(v as i64));
            }
            0x8a | 0x8b => {
                let n = if op == 0x8a {
                    src.u8()? as u64
                } else {
                    src.u32()? as u64
                };
                let bytes = src.bytes(n)?;
                self.stack.push(long(&bytes));
            }
            b'I' => {
                let line = src.line()?;
                let v = match line.trim() {
                    "01" => Value::Bool(true),
                    "00" => Value::Bool(false),
                    t => Value::Int(t.parse().map_err(|_| format!("INT of `{t}`"))?),
                };
                self.stack.push(v);
            }
            b'G' => {
                src.array::<8>()?;
                self.stack.push(Value::Float);
            }
            b'F' => {
                src.line()?;
                self.stack.push(Value::Float);
            }
            b't' => {
                let items = self.pop_mark()?;
                self.push_tuple(items)?;
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.pop()?);
                }
                items.reverse();
                self.push_tuple(items)?;
            }
            b'l' => {
                let items = self.pop_mark()?.into_iter().map(flat).collect();
                self.stack.push(Value::List(Rc::new(RefCell::new(items))));
            }
            b'd' => {
                let items: Vec<Value> = self.pop_mark()?.into_iter().map(flat).collect();
                if !items.len().is_multiple_of(2) {
                    return Err("DICT with a key and no value".into());
                }
                self.name_tensors(&items);
                self.stack.push(Value::Dict(Rc::new(RefCell::new(items))));
            }
            b'a' => {
                let v = self.pop()?;
                self.extend(vec![v])?;
            }
            b'e' | b'u' => {
                let items = self.pop_mark()?;
                self.extend(items)?;
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                self.extend(vec![k, v])?;
            }
            b'Q' => {
                let pid = self.pop()?;
                let v = self.persistent_load(pid)?;
                self.stack.push(v);
            }
            b'P' => {
                return Err("a text persistent id (PERSID), which torch.save does not write".into())
            }
            b'R' => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let v = self.reduce(callable, args)?;
                self.stack.push(v);
            }
            0x81 => {
                self.pop()?;
                self.pop()?;
                self.stack.push(Value::Object);
            }
            b'b' => {
                self.pop()?; // the state (an OrderedDict's `_metadata`, ...); the object stays
                self.stack.last().ok_or("BUILD with no object")?;
            }
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let v = self.stack.last().ok_or("DUP on an empty stack")?.clone();
                self.stack.push(v);
            }
            _ => return Err("an opcode torch.save does not write".into()),
        }
        Ok(())
    }
}

/// A value as a list or dict item: containers become opaque objects.
fn flat(v: Value) -> Value {
    match v {
        Value::Tuple(_) | Value::List(_) | Value::Dict(_) => Value::Object,
        other => other,
    }
}

/// A LONG1/LONG4 integer (little-endian two's complement).
fn long(bytes: &[u8]) -> Value {
    if bytes.len() <= 8 {
        let neg = bytes.last().is_some_and(|b| b & 0x80 != 0);
        let mut a = [if neg { 0xff } else { 0 }; 8];
        a[..bytes.len()].copy_from_slice(bytes);
        return Value::Int(i64::from_le_bytes(a));
    }
    if bytes.len() <= 16 && bytes.last().is_some_and(|b| b & 0x80 == 0) {
        let mut a = [0u8; 16];
        a[..bytes.len()].copy_from_slice(bytes);
        return Value::BigInt(u128::from_le_bytes(a));
    }
    Value::Object
}

/// Checks every tensor against its storage: dtype, contiguous strides, bounds.
fn check_tensors(layout: &Layout) -> std::result::Result<(), String> {
    let mut dtype_of: BTreeMap<&str, &str> = BTreeMap::new();
    for (i, t) in layout.tensors.iter().enumerate() {
        let name = t
            .name
            .as_ref()
            .map(|n| format!("tensor `{n}`"))
            .unwrap_or_else(|| format!("tensor {i}"));
        let storage = layout
            .storages
            .get(&t.storage)
            .ok_or_else(|| format!("{name}: its storage `{}` is not described", t.storage))?;
        if let Some(seen) = dtype_of.insert(&t.storage, &storage.type_name) {
            if seen != storage.type_name {
                return Err(format!("{name}: storage `{}` has two types", t.storage));
            }
        }
        if t.size.len() != t.stride.len() {
            return Err(format!(
                "{name}: a size of {} dimensions with a stride of {}",
                t.size.len(),
                t.stride.len()
            ));
        }
        let mut numel: u64 = 1;
        for &d in &t.size {
            let d =
                u64::try_from(d).map_err(|_| format!("{name}: a negative size {:?}", t.size))?;
            numel = numel
                .checked_mul(d)
                .ok_or_else(|| format!("{name}: a size {:?} too large to count", t.size))?;
        }
        if numel > 0 {
            // The reader reads each tensor as a contiguous run of its storage.
            let mut expect: i64 = 1;
            for (k, (&d, &s)) in t.size.iter().zip(&t.stride).enumerate().rev() {
                if d > 1 && s != expect {
                    return Err(format!(
                        "{name}: stride {:?} for size {:?} (dimension {k}: {s}, the contiguous \
                         layout has {expect}): only contiguous tensors are read",
                        t.stride, t.size
                    ));
                }
                expect = expect.saturating_mul(d);
            }
        }
        let offset = u64::try_from(t.offset)
            .map_err(|_| format!("{name}: a negative storage offset {}", t.offset))?;
        let end = offset.saturating_add(numel);
        if end > storage.numel {
            return Err(format!(
                "{name}: offset {offset} + {numel} elements runs past its storage `{}` of {} \
                 elements",
                t.storage, storage.numel
            ));
        }
    }
    Ok(())
}

/// Whether `path` starts like a legacy-format file (the pickled magic number).
fn is_legacy(head: &[u8]) -> bool {
    let mut magic = [0x80, 0x02, 0x8a, 0x0a, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x2e];
    magic[4..14].copy_from_slice(&LEGACY_MAGIC.to_le_bytes()[..10]);
    head.starts_with(&magic)
}

/// Checks a `torch.save` file's layout against its bytes (see the module docs). Files in
/// neither the legacy nor the zip format (a tar of the oldest PyTorch, a bare pickle) are left
/// to the reader.
pub(crate) fn check(path: &Path) -> Result<()> {
    let file = std::fs::File::open(path).map_err(|e| CbwError::io(path, e))?;
    let end = file.metadata().map_err(|e| CbwError::io(path, e))?.len();
    let mut head = Vec::with_capacity(15);
    (&file)
        .take(15)
        .read_to_end(&mut head)
        .map_err(|e| CbwError::io(path, e))?;
    if is_legacy(&head) {
        let file = std::fs::File::open(path).map_err(|e| CbwError::io(path, e))?;
        let mut src = Source {
            inner: std::io::BufReader::new(file),
            pos: 0,
            end,
        };
        return check_legacy(&mut src).map_err(|m| {
            fail(
                path,
                format!("not a sound PyTorch checkpoint (legacy format): {m}"),
            )
        });
    }
    if head.starts_with(b"PK\x03\x04") {
        return check_zip(path).map_err(|m| {
            fail(
                path,
                format!("not a sound PyTorch checkpoint (zip format): {m}"),
            )
        });
    }
    Ok(())
}

fn check_legacy(
    src: &mut Source<std::io::BufReader<std::fs::File>>,
) -> std::result::Result<(), String> {
    let mut m = Machine::default();
    match m.run(src)? {
        Value::BigInt(v) if v == LEGACY_MAGIC => {}
        _ => return Err("the first pickle is not the magic number".into()),
    }
    match m.run(src)? {
        Value::Int(_) => {}
        other => return Err(format!("the protocol-version pickle is {other:?}")),
    }
    if let Value::Dict(info) = m.run(src)? {
        for kv in info.borrow().chunks(2) {
            if let [Value::Str(k), Value::Bool(false)] = kv {
                if &**k == "little_endian" {
                    return Err(
                        "it was saved on a big-endian machine (`little_endian: False`): \
                                only little-endian checkpoints are read"
                            .into(),
                    );
                }
            }
        }
    } else {
        return Err("the system-info pickle is not a dict".into());
    }
    m.run(src)?;
    let layout = std::mem::take(&mut m.layout);
    let keys = match m.run(src)? {
        Value::List(keys) => keys
            .borrow()
            .iter()
            .map(|k| match k {
                Value::Str(s) => Ok(s.to_string()),
                other => Err(format!("a storage key that is not text: {other:?}")),
            })
            .collect::<std::result::Result<Vec<_>, _>>()?,
        other => return Err(format!("the storage-key pickle is {other:?}, not a list")),
    };
    for key in layout.storages.keys() {
        if !keys.contains(key) {
            return Err(format!(
                "storage `{key}` is used but not in the file's storage list"
            ));
        }
    }
    for key in &keys {
        let storage = layout
            .storages
            .get(key)
            .ok_or_else(|| format!("storage `{key}` is listed but no tensor describes it"))?;
        let at = src.pos;
        let count = i64::from_le_bytes(src.array().map_err(|_| {
            format!(
                "the file ends at byte {} before storage `{key}`'s element count",
                src.end
            )
        })?);
        if count != storage.numel as i64 {
            return Err(format!(
                "byte {at}: storage `{key}` says {count} elements where its description says {} \
                 ({})",
                storage.numel, storage.type_name
            ));
        }
        let bytes = storage.numel * storage.element_size;
        if bytes > src.end - src.pos {
            return Err(format!(
                "storage `{key}` needs {bytes} bytes from byte {} and the file ends at {}: it is \
                 cut short",
                src.pos, src.end
            ));
        }
        // Within the file (checked above), so it fits an i64.
        src.inner
            .seek_relative(bytes as i64)
            .map_err(|e| format!("storage `{key}`: {e}"))?;
        src.pos += bytes;
    }
    if src.pos != src.end {
        return Err(format!(
            "{} bytes follow the last storage (byte {} of {})",
            src.end - src.pos,
            src.pos,
            src.end
        ));
    }
    check_tensors(&layout)
}

fn check_zip(path: &Path) -> std::result::Result<(), String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut archive =
        zip::ZipArchive::new(std::io::BufReader::new(file)).map_err(|e| format!("{e}"))?;
    let pickles: Vec<String> = archive
        .file_names()
        .filter(|n| *n == "data.pkl" || n.ends_with("/data.pkl"))
        .map(str::to_string)
        .collect();
    let [pickle] = pickles.as_slice() else {
        return Err(format!(
            "{} `data.pkl` entries where one is expected",
            pickles.len()
        ));
    };
    let prefix = pickle.strip_suffix("data.pkl").unwrap_or("").to_string();
    // The byte order of the storages ("little" or "big"; absent in older files, which are
    // little-endian): the reader takes every storage as little-endian.
    let byteorder = format!("{prefix}byteorder");
    if let Ok(entry) = archive.by_name(&byteorder) {
        let mut text = String::new();
        let _ = entry.take(64).read_to_string(&mut text);
        if text.trim() != "little" {
            return Err(format!(
                "its tensor data is stored {:?}-endian (`{byteorder}`): only little-endian \
                 checkpoints are read; re-save it with torch.save on a little-endian machine",
                text.trim()
            ));
        }
    }
    let layout = {
        let entry = archive
            .by_name(pickle)
            .map_err(|e| format!("`{pickle}`: {e}"))?;
        let size = entry.size();
        if size > MAX_ZIP_PICKLE {
            return Err(format!(
                "`{pickle}` is {size} bytes (at most {MAX_ZIP_PICKLE} taken)"
            ));
        }
        let mut bytes = Vec::new();
        entry
            .take(size)
            .read_to_end(&mut bytes)
            .map_err(|e| format!("`{pickle}`: {e}"))?;
        let mut src = Source {
            end: bytes.len() as u64,
            inner: bytes.as_slice(),
            pos: 0,
        };
        let mut m = Machine::default();
        m.run(&mut src).map_err(|e| format!("`{pickle}`: {e}"))?;
        m.layout
    };
    for (key, storage) in &layout.storages {
        let name = format!("{prefix}data/{key}");
        let mut entry = archive
            .by_name(&name)
            .map_err(|_| format!("storage `{key}` has no entry `{name}`"))?;
        let size = entry.size();
        let expect = storage.numel.saturating_mul(storage.element_size);
        if size != expect {
            return Err(format!(
                "`{name}` holds {size} bytes where storage `{key}` ({} x {}) needs {expect}",
                storage.numel, storage.type_name
            ));
        }
        // Read through once: the zip reader checks the entry's CRC-32 at its end (the tensor
        // reader reads byte ranges, which it does not).
        std::io::copy(&mut entry, &mut std::io::sink())
            .map_err(|e| format!("`{name}` does not read back as written: {e}"))?;
    }
    check_tensors(&layout)
}
