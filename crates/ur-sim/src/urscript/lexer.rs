//! URScript tokens, one line at a time (a statement never spans lines in the subset).

use super::ParseError;

#[derive(Debug, Clone, PartialEq)]
pub enum Token {
    Ident(String),
    /// A number literal; `integer` when it has no point or exponent.
    Number {
        value: f64,
        integer: bool,
    },
    Str(String),
    /// `p[`: the start of a pose literal.
    PoseOpen,
    Punct(&'static str),
}

const PUNCTUATION: &[&str] =
    &["==", "!=", "<=", ">=", "(", ")", "[", "]", ",", ":", "=", "<", ">", "+", "-", "*", "/", "%"];

/// The tokens of one source line (`line` counts from 1, for errors); a `#` starts a
/// comment to the end of the line.
pub fn tokens(text: &str, line: usize) -> Result<Vec<Token>, ParseError> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_whitespace() {
            i += 1;
        } else if c == '#' {
            break;
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            let word: String = chars[start..i].iter().collect();
            if word == "p" && chars.get(i) == Some(&'[') {
                i += 1;
                out.push(Token::PoseOpen);
            } else {
                out.push(Token::Ident(word));
            }
        } else if c.is_ascii_digit() || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit())) {
            let start = i;
            let mut integer = true;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                integer &= chars[i] != '.';
                i += 1;
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                integer = false;
                i += 1;
                if i < chars.len() && (chars[i] == '+' || chars[i] == '-') {
                    i += 1;
                }
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            let text: String = chars[start..i].iter().collect();
            let value =
                text.parse::<f64>().map_err(|_| ParseError { line, message: format!("`{text}` is not a number") })?;
            out.push(Token::Number { value, integer });
        } else if c == '"' || c == '\'' {
            let start = i + 1;
            i = start;
            while i < chars.len() && chars[i] != c {
                i += 1;
            }
            if i == chars.len() {
                return Err(ParseError { line, message: "unterminated string".into() });
            }
            out.push(Token::Str(chars[start..i].iter().collect()));
            i += 1;
        } else {
            let rest: String = chars[i..chars.len().min(i + 2)].iter().collect();
            let Some(p) = PUNCTUATION.iter().find(|p| rest.starts_with(**p)) else {
                return Err(ParseError { line, message: format!("unexpected character `{c}`") });
            };
            out.push(Token::Punct(p));
            i += p.len();
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_poses_strings_and_comments() {
        let t = tokens("x = p[1, -2.5e-1] + 3 # note", 1).unwrap();
        assert_eq!(t[0], Token::Ident("x".into()));
        assert_eq!(t[2], Token::PoseOpen);
        assert_eq!(t[3], Token::Number { value: 1.0, integer: true });
        assert_eq!(t[6], Token::Number { value: 0.25, integer: false });
        assert_eq!(t.len(), 10);
        assert_eq!(tokens("textmsg(\"a b\")", 1).unwrap()[2], Token::Str("a b".into()));
        assert_eq!(tokens("a != b", 1).unwrap()[1], Token::Punct("!="));
        let e = tokens("x = $", 7).unwrap_err();
        assert_eq!(e.line, 7);
    }
}
